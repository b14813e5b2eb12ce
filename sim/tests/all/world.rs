//! World loading, shipped worlds, map import, rendering and error messages.

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use sim::world::{AUTO_TOUR_CLEARANCE, START_CLEARANCE, WAYPOINT_CLEARANCE};
use sim::{DVec2, Person, PosePosition, World, WorldError};
use std::path::{Path, PathBuf};

/// Clearance every shipped mapping route keeps from walls, metres.
const ROUTE_CLEARANCE: f64 = 0.35;

fn worlds_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../worlds")
}

#[test]
fn every_builtin_loads_with_free_start_and_clear_mapping_route() {
    assert!(World::builtin_names().len() >= 5);
    for &name in World::builtin_names() {
        let w = World::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(w.name, name);
        assert!(!w.geometry.shapes().is_empty(), "{name}");
        let s = w.start.position();
        assert!(
            w.geometry.signed_distance(s) > START_CLEARANCE,
            "{name}: start {s:?} too close to a wall"
        );
        assert!(
            w.mapping_route.len() >= 2,
            "{name}: mapping route too short"
        );
        for (i, seg) in w.mapping_route.windows(2).enumerate() {
            assert!(
                w.segment_clear(seg[0], seg[1], ROUTE_CLEARANCE),
                "{name}: mapping segment {i} {:?} -> {:?} comes within {ROUTE_CLEARANCE} m of a wall (distance {:.3})",
                seg[0],
                seg[1],
                w.geometry.segment_distance(seg[0], seg[1])
            );
        }
        assert_eq!(
            w.first_blocked_segment(&w.mapping_route, ROUTE_CLEARANCE),
            None
        );
        for (rname, r) in &w.routes {
            for p in r {
                assert!(
                    w.geometry.is_free(*p, WAYPOINT_CLEARANCE),
                    "{name}/{rname}: {p:?}"
                );
            }
        }
        // The start is where the tour begins, so the robot can follow it.
        assert!(
            w.segment_clear(s, w.mapping_route[0], ROUTE_CLEARANCE),
            "{name}"
        );
    }
}

#[test]
fn builtins_also_load_by_path_and_match() {
    for &name in World::builtin_names() {
        let path = worlds_dir().join(format!("{name}.toml"));
        let by_path = World::load(path.to_str().unwrap()).unwrap_or_else(|e| panic!("{name}: {e}"));
        let by_name = World::load(name).unwrap();
        assert_eq!(
            by_path.geometry.shapes(),
            by_name.geometry.shapes(),
            "{name}"
        );
        assert_eq!(by_path.mapping_route, by_name.mapping_route, "{name}");
        assert_eq!(by_path.start, by_name.start, "{name}");
    }
}

#[test]
fn shipped_worlds_have_the_promised_shape() {
    let inhouse = World::load("inhouse").unwrap();
    let (min, max) = inhouse.geometry.bounds();
    let size = max - min;
    assert!(
        (31.0..=33.5).contains(&size.x) && (16.0..=18.0).contains(&size.y),
        "{size:?}"
    );
    assert_eq!(inhouse.people.len(), 2);

    let corridor = World::load("long_corridor").unwrap();
    let (min, max) = corridor.geometry.bounds();
    assert!(max.x - min.x >= 40.0);
    // Only a handful of features besides the four walls.
    assert!(corridor.geometry.shapes().len() <= 10);
}

/// Ray distances from the centre of each office in 16 directions.
fn signature(w: &World, c: DVec2) -> Vec<f64> {
    (0..16)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 16.0 + 0.1;
            w.geometry
                .ray_cast(c, DVec2::new(libm::cos(a), libm::sin(a)), 30.0)
                .unwrap_or(f64::INFINITY)
        })
        .collect()
}

#[test]
fn similar_offices_are_identical_but_one() {
    let w = World::load("similar_offices").unwrap();
    // Room centres from the world file: 8 rooms 4 m wide above a 2.2 m corridor.
    let centres: Vec<DVec2> = (0..8)
        .map(|i| DVec2::new(2.0 + 4.0 * i as f64, 2.2 + 2.25))
        .collect();
    let sigs: Vec<Vec<f64>> = centres.iter().map(|&c| signature(&w, c)).collect();
    let differs: Vec<usize> = (0..8)
        .filter(|&i| {
            sigs[i]
                .iter()
                .zip(&sigs[0])
                .any(|(a, b)| (a - b).abs() > 1e-9 && !(a.is_infinite() && b.is_infinite()))
        })
        .collect();
    assert_eq!(differs, vec![4], "exactly office 5 should differ");
    // Every room centre is visited by the generated mapping tour.
    for c in &centres {
        assert!(
            w.mapping_route.iter().any(|p| (*p - *c).length() < 1e-9),
            "room centre {c:?} not on the tour"
        );
    }
}

#[test]
fn person_positions_follow_the_path() {
    let p = Person {
        radius: 0.25,
        path: vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 3.0),
        ],
        speed: 2.0,
        start_time: 1.0,
        looped: false,
    };
    assert_eq!(p.position_at(0.5), None);
    assert_eq!(p.position_at(1.0), Some(DVec2::new(0.0, 0.0)));
    let q = p.position_at(2.0).unwrap();
    assert!((q - DVec2::new(2.0, 0.0)).length() < 1e-12);
    let q = p.position_at(3.5).unwrap();
    assert!((q - DVec2::new(4.0, 1.0)).length() < 1e-12);
    assert_eq!(p.position_at(1.0 + 7.0 / 2.0 + 0.01), None);
    // Looped: the closing leg (4,3) -> (0,0) is 5 m, total 12 m = 6 s.
    let l = Person {
        looped: true,
        ..p.clone()
    };
    let a = l.position_at(2.0).unwrap();
    let b = l.position_at(2.0 + 6.0).unwrap();
    assert!((a - b).length() < 1e-9);
    let c = l.position_at(1.0 + 9.5 / 2.0).unwrap(); // 2.5 m along the closing leg
    assert!((c - DVec2::new(2.0, 1.5)).length() < 1e-9, "{c:?}");
    let stand = Person {
        path: vec![DVec2::new(1.0, 2.0)],
        ..p
    };
    assert_eq!(stand.position_at(100.0), Some(DVec2::new(1.0, 2.0)));
}

// ---------------------------------------------------------------------------
// Errors.

fn err_of(text: &str) -> WorldError {
    World::from_toml_str(text, "test.toml").expect_err("expected an error")
}

const ROOM: &str = "start = [1.0, 1.0, 0.0]\n\n[[wall]]\npoints = [[0, 0], [4, 0], [4, 3], [0, 3]]\nclosed = true\nthickness = 0.1\n";

#[test]
fn a_valid_small_world_loads() {
    let w = World::from_toml_str(ROOM, "room.toml").unwrap();
    assert_eq!(w.name, "room");
    assert_eq!(w.geometry.shapes().len(), 4);
    // No authored tour: an automatic one is generated and stays clear.
    assert!(w.mapping_route.len() >= 2);
    for s in w.mapping_route.windows(2) {
        assert!(w.segment_clear(s[0], s[1], AUTO_TOUR_CLEARANCE));
    }
}

#[test]
fn malformed_toml_names_file_and_line() {
    let msg = err_of("start = [1.0, 1.0, 0.0]\n[[wall]\npoints = []\n").to_string();
    assert!(msg.starts_with("test.toml:2:"), "{msg}");
}

#[test]
fn unknown_key_names_key_and_line() {
    let text = format!("{ROOM}\n[[box]]\ncenter = [2, 2]\nsize = [0.2, 0.2]\ncolour = \"red\"\n");
    let e = err_of(&text);
    let msg = e.to_string();
    assert!(msg.contains("colour"), "{msg}");
    assert!(matches!(e, WorldError::Syntax { line: 11, .. }), "{msg}");
}

#[test]
fn wrong_type_is_a_syntax_error() {
    let msg = err_of(&format!(
        "{ROOM}\n[[circle]]\ncenter = [2, 2]\nradius = \"big\"\n"
    ))
    .to_string();
    assert!(msg.starts_with("test.toml:10:"), "{msg}");
}

#[test]
fn negative_thickness_is_rejected_with_line() {
    let text = "start = [1, 1, 0]\n\n[[wall]]\npoints = [[0, 0], [4, 0]]\nthickness = -0.1\n";
    let e = err_of(text);
    let msg = e.to_string();
    assert!(msg.contains("thickness must be > 0"), "{msg}");
    match e {
        WorldError::Validation { line: Some(l), .. } => assert_eq!(l, 5, "{msg}"),
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn start_inside_a_wall_is_rejected() {
    let text = ROOM.replace("start = [1.0, 1.0, 0.0]", "start = [4.0, 1.5, 0.0]");
    let msg = err_of(&text).to_string();
    assert!(
        msg.contains("start") && msg.contains("inside a wall"),
        "{msg}"
    );
    assert!(msg.starts_with("test.toml:1:"), "{msg}");
}

#[test]
fn route_waypoint_in_a_wall_is_rejected() {
    let text = format!("{ROOM}\n[routes]\nbad = [[1, 1], [0, 1.5]]\n");
    let msg = err_of(&text).to_string();
    assert!(
        msg.contains("route `bad`") && msg.contains("waypoint 2"),
        "{msg}"
    );
}

#[test]
fn other_invalid_values_are_explained() {
    let cases = [
        (
            format!("{ROOM}\n[[box]]\ncenter = [2, 2]\nsize = [0.0, 0.2]\n"),
            "size must be > 0",
        ),
        (
            format!("{ROOM}\n[[polygon]]\npoints = [[1, 1], [3, 1], [2, 1.2], [3, 2], [1, 2]]\n"),
            "not convex",
        ),
        (
            format!("{ROOM}\n[[polygon]]\npoints = [[1, 1], [2, 1], [3, 1]]\n"),
            "degenerate",
        ),
        (
            format!("{ROOM}\n[[wall]]\npoints = [[1, 1], [1, 1]]\n"),
            "zero length",
        ),
        (
            format!("{ROOM}\n[[person]]\nradius = 0.2\npath = [[1, 1]]\nspeed = 0.0\n"),
            "speed must be > 0",
        ),
        (
            format!("{ROOM}\n[[office_row]]\ncount = 0\nroom_size = [4, 4]\ncorridor_width = 2\n"),
            "count must be at least 1",
        ),
        (
            "[[box]]\ncenter = [0, 0]\nsize = [1, 1]\nstart = 3\n".to_string(),
            "start",
        ),
        ("name = \"empty\"\n".to_string(), "no walls"),
        (format!("map = \"missing.yaml\"\n{ROOM}"), "missing.yaml"),
    ];
    for (text, needle) in cases {
        let msg = err_of(&text).to_string();
        assert!(msg.contains(needle), "expected `{needle}` in: {msg}");
        assert!(msg.starts_with("test.toml"), "{msg}");
    }
}

#[test]
fn unknown_world_name_lists_the_builtins() {
    let msg = World::load("no_such_world").unwrap_err().to_string();
    assert!(msg.contains("unknown world `no_such_world`"), "{msg}");
    assert!(msg.contains("inhouse") && msg.contains(".toml"), "{msg}");
    let msg = World::load("/nonexistent/dir/w.toml")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("/nonexistent/dir/w.toml"), "{msg}");
}

// ---------------------------------------------------------------------------
// map_server import.

/// Binary PGM from rows (row 0 = top of the image).
fn pgm(rows: &[&[u8]]) -> Vec<u8> {
    let mut out = format!("P5\n{} {}\n255\n", rows[0].len(), rows.len()).into_bytes();
    for r in rows {
        out.extend_from_slice(r);
    }
    out
}

#[test]
fn map_import_places_occupied_pixels_at_map_coordinates() {
    const O: u8 = 0; // occupied (black)
    const F: u8 = 254; // free
    const U: u8 = 205; // unknown
    let rows: [&[u8]; 4] = [
        &[O, O, F, F, F, U],
        &[O, O, F, F, O, U],
        &[O, O, F, F, F, U],
        &[F, F, F, O, F, F],
    ];
    let occupied = |col: usize, row: usize| rows[row][col] == O;
    let (res, ox, oy) = (0.5, 1.0, -2.0);
    for negate in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        // With `negate`, the same occupancy is stored with inverted pixel values.
        let stored: Vec<Vec<u8>> = rows
            .iter()
            .map(|r| {
                r.iter()
                    .map(|&v| if negate { 255 - v } else { v })
                    .collect()
            })
            .collect();
        let img = pgm(&stored.iter().map(Vec::as_slice).collect::<Vec<_>>());
        std::fs::write(dir.path().join("m.pgm"), img).unwrap();
        let yaml = format!(
            "image: m.pgm\nresolution: {res}\norigin: [{ox}, {oy}, 0.0]\nnegate: {}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
            negate as u8
        );
        let yaml_path = dir.path().join("m.yaml");
        std::fs::write(&yaml_path, yaml).unwrap();
        let w = World::load(yaml_path.to_str().unwrap()).unwrap_or_else(|e| panic!("{e}"));
        // The 2 x 3 block merges into one rectangle: 3 rectangles in all.
        assert_eq!(w.geometry.shapes().len(), 3, "negate {negate}");
        for row in 0..4 {
            for col in 0..6 {
                // Row 0 is the top (largest y).
                let c = DVec2::new(
                    ox + (col as f64 + 0.5) * res,
                    oy + ((3 - row) as f64 + 0.5) * res,
                );
                let sd = w.geometry.signed_distance(c);
                if occupied(col, row) {
                    // Every occupied pixel here is one pixel wide in x.
                    assert!((sd + res / 2.0).abs() < 1e-9, "({col},{row}) sd {sd}");
                } else {
                    assert!(sd > 0.0, "({col},{row}) should be free, sd {sd}");
                }
            }
        }
        let (min, max) = w.geometry.bounds();
        assert!((min - DVec2::new(1.0, -2.0)).length() < 1e-12, "{min:?}");
        assert!(
            (max - DVec2::new(1.0 + 2.5, -2.0 + 2.0)).length() < 1e-12,
            "{max:?}"
        );
    }
}

#[test]
fn map_yaml_errors_are_explained() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("m.pgm"), pgm(&[&[0, 254], &[254, 254]])).unwrap();
    let cases = [
        (
            "image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n",
            "resolution",
        ),
        (
            "image: nope.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
            "nope.pgm",
        ),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 3\n",
            "negate",
        ),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfoo: 1\n",
            "foo",
        ),
    ];
    for (yaml, needle) in cases {
        let p = dir.path().join("bad.yaml");
        std::fs::write(&p, yaml).unwrap();
        let msg = World::load(p.to_str().unwrap()).unwrap_err().to_string();
        assert!(
            msg.contains(needle) && msg.contains("bad.yaml"),
            "expected `{needle}`: {msg}"
        );
    }
}

#[test]
fn toml_world_can_reference_a_map_relative_to_itself() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("maps");
    std::fs::create_dir(&sub).unwrap();
    // A 3 m x 2 m room of 0.1 m cells with 1-cell walls.
    let (w, h) = (30usize, 20usize);
    let mut data = Vec::new();
    for r in 0..h {
        for c in 0..w {
            let edge = r == 0 || c == 0 || r == h - 1 || c == w - 1;
            data.push(if edge { 0 } else { 254 });
        }
    }
    let rows: Vec<&[u8]> = data.chunks(w).collect();
    std::fs::write(sub.join("room.pgm"), pgm(&rows)).unwrap();
    std::fs::write(
        sub.join("room.yaml"),
        "image: room.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n",
    )
    .unwrap();
    let toml = dir.path().join("w.toml");
    std::fs::write(&toml, "map = \"maps/room.yaml\"\nstart = [1.5, 1.0, 0.0]\n[[box]]\ncenter = [2.5, 1.5]\nsize = [0.2, 0.2]\n").unwrap();
    let world = World::load(toml.to_str().unwrap()).unwrap();
    // 4 merged wall rectangles (top row, bottom row, left and right columns
    // merge into 2 runs per middle row -> 2 vertical rectangles) + the box.
    assert_eq!(world.geometry.shapes().len(), 5);
    let d = world
        .geometry
        .ray_cast(DVec2::new(1.5, 1.0), DVec2::new(-1.0, 0.0), 10.0)
        .unwrap();
    assert!((d - 1.4).abs() < 1e-9, "{d}");
}

#[test]
fn bare_map_world_gets_a_start_and_an_automatic_tour() {
    let w = World::load(worlds_dir().join("ros_map.yaml").to_str().unwrap()).unwrap();
    assert!(w.geometry.is_free(w.start.position(), START_CLEARANCE));
    assert!(w.mapping_route.len() > 10);
    for s in w.mapping_route.windows(2) {
        assert!(w.segment_clear(s[0], s[1], AUTO_TOUR_CLEARANCE));
    }
    // The tour stays inside the building (x in [-4.5, 9.5], y in [-2.5, 6.5]).
    for p in &w.mapping_route {
        assert!(p.x > -4.5 && p.x < 9.5 && p.y > -2.5 && p.y < 6.5, "{p:?}");
    }
    // It reaches both rooms (either side of the wall at x = 2).
    assert!(w.mapping_route.iter().any(|p| p.x < 1.5) && w.mapping_route.iter().any(|p| p.x > 3.0));
}

// ---------------------------------------------------------------------------
// The shipped ROS map is reproducible from this generator.

/// The shipped `worlds/ros_map.pgm`: a 15 m x 10 m map at 0.05 m, origin
/// (-5, -3), map_server values (0 occupied, 254 free, 205 unknown), with
/// slightly ragged wall faces.
fn ros_map_pgm() -> Vec<u8> {
    let (w, h, res, ox, oy) = (300usize, 200usize, 0.05, -5.0, -3.0);
    let inb = |x: f64, y: f64, x0: f64, x1: f64, y0: f64, y1: f64| {
        x >= x0 && x <= x1 && y >= y0 && y <= y1
    };
    let mut rng = Pcg64Mcg::new(0x005e_ed0f_0a11);
    let mut out = format!("P5\n# enmbench ros_map\n{w} {h}\n255\n").into_bytes();
    for row in 0..h {
        let b = h - 1 - row;
        for col in 0..w {
            let x = ox + (col as f64 + 0.5) * res;
            let y = oy + (b as f64 + 0.5) * res;
            let outer = inb(x, y, -4.65, 9.65, -2.65, 6.65);
            let inner = inb(x, y, -4.5, 9.5, -2.5, 6.5);
            let solid = (outer && !inner)
                || (inb(x, y, 2.0, 2.15, -2.5, 6.5) && !(1.5..=2.7).contains(&y))
                || inb(x, y, 2.15, 6.0, 3.0, 3.15)
                || inb(x, y, -4.5, -3.7, 5.7, 6.5)
                || x * x + y * y <= 0.25 * 0.25
                || inb(x, y, 7.5, 9.5, -2.5, -1.8);
            let v = if !outer {
                205
            } else if solid {
                0
            } else if !inb(x, y, -4.45, 9.45, -2.45, 6.45) {
                // Ragged inner face of the outer walls.
                if rng.next_u64().is_multiple_of(4) {
                    0
                } else {
                    254
                }
            } else {
                254
            };
            out.push(v);
        }
    }
    out
}

#[test]
fn shipped_ros_map_matches_its_generator() {
    let shipped = std::fs::read(worlds_dir().join("ros_map.pgm")).unwrap();
    assert!(
        shipped == ros_map_pgm(),
        "worlds/ros_map.pgm differs from the generator; run `cargo test -p sim --test world -- --ignored write_ros_map`"
    );
}

#[test]
#[ignore = "writes worlds/ros_map.pgm"]
fn write_ros_map() {
    std::fs::write(worlds_dir().join("ros_map.pgm"), ros_map_pgm()).unwrap();
}

// ---------------------------------------------------------------------------
// Rendering.

#[test]
fn render_png_draws_walls_black_and_free_space_white() {
    let w = World::load("box_room").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("box.png");
    let ppm = 20.0;
    w.render_png(&path, ppm).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    // Content bounds (walls -0.05 .. 6.05 x -0.05 .. 4.05) plus 0.5 m margin.
    let (min_x, max_y) = (-0.55, 4.55);
    assert!(
        img.width().abs_diff((7.1 * ppm) as u32) <= 1,
        "{}",
        img.width()
    );
    let pixel = |x: f64, y: f64| {
        img.get_pixel(((x - min_x) * ppm) as u32, ((max_y - y) * ppm) as u32)
            .0
    };
    assert_eq!(pixel(3.0, 0.0), [0, 0, 0], "south wall");
    assert_eq!(pixel(0.0, 2.0), [0, 0, 0], "west wall");
    assert_eq!(pixel(5.0, 0.6), [255, 255, 255], "free floor");
    assert_eq!(pixel(5.4, 3.4), [140, 140, 140], "furniture box (y up)");
    assert_eq!(pixel(3.0, -0.4), [255, 255, 255], "margin");
    let bad = w
        .render_png(&dir.path().join("no/such/dir/x.png"), ppm)
        .unwrap_err();
    assert!(bad.to_string().contains("x.png"), "{bad}");
    assert!(w.render_png(&path, 0.0).is_err());
}

#[test]
fn random_worlds_round_trip_through_toml() {
    // Random boxes in a room: the loaded geometry has exactly the authored
    // solids (4 walls + boxes) and keeps the free start.
    let mut rng = Pcg64Mcg::new(7);
    for _ in 0..20 {
        let mut text = String::from(ROOM);
        let n = 1 + rng.next_u64() % 4;
        for _ in 0..n {
            let x = 2.0 + (rng.next_u64() % 100) as f64 / 100.0;
            let y = 1.0 + (rng.next_u64() % 100) as f64 / 100.0;
            text.push_str(&format!(
                "\n[[box]]\ncenter = [{x}, {y}]\nsize = [0.3, 0.2]\nrotation = 0.4\n"
            ));
        }
        let w = World::from_toml_str(&text, "r.toml").unwrap();
        assert_eq!(w.geometry.shapes().len(), 4 + n as usize);
    }
}

#[test]
#[ignore = "writes PNGs of every built-in world to $RENDER_DIR (default /tmp)"]
fn render_all_builtins() {
    let dir = std::env::var("RENDER_DIR").unwrap_or_else(|_| "/tmp".into());
    for &name in World::builtin_names() {
        let w = World::load(name).unwrap();
        let tour: f64 = w
            .mapping_route
            .windows(2)
            .map(|s| (s[1] - s[0]).length())
            .sum();
        println!(
            "{name}: {} shapes, tour {} points {tour:.1} m",
            w.geometry.shapes().len(),
            w.mapping_route.len()
        );
        w.render_png(&Path::new(&dir).join(format!("{name}.png")), 25.0)
            .unwrap();
    }
    let w = World::load(worlds_dir().join("ros_map.yaml").to_str().unwrap()).unwrap();
    let tour: f64 = w
        .mapping_route
        .windows(2)
        .map(|s| (s[1] - s[0]).length())
        .sum();
    println!(
        "ros_map.yaml (auto tour): {} points {tour:.1} m",
        w.mapping_route.len()
    );
    w.render_png(&Path::new(&dir).join("ros_map_auto.png"), 25.0)
        .unwrap();
}

#[test]
fn a_meta_table_is_kept_and_does_not_change_the_world() {
    let body = "[[wall]]\npoints = [[0, 0], [6, 0], [6, 4], [0, 4]]\nclosed = true\n";
    let plain = World::from_toml_str(body, "plain.toml").unwrap();
    let with = World::from_toml_str(
        &format!("{body}\n[meta]\nfamily = \"offices\"\nambiguity_places = 3\n"),
        "meta.toml",
    )
    .unwrap();
    assert!(plain.meta.is_empty());
    assert_eq!(with.meta["family"].as_str(), Some("offices"));
    assert_eq!(with.meta["ambiguity_places"].as_integer(), Some(3));
    assert_eq!(with.geometry.shapes().len(), plain.geometry.shapes().len());
    assert_eq!(with.mapping_route, plain.mapping_route);
    // Unknown keys outside [meta] are still refused.
    assert!(World::from_toml_str(&format!("colour = 1\n{body}"), "bad.toml").is_err());
}
