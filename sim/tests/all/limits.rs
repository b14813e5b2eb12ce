//! Sizes taken from world files and maps are bounded before anything is
//! allocated from them: each absurd value is a clear error (file, line,
//! the limit and what to change), and real buildings still load.

use sim::geometry::{MAX_RASTER_CELLS, raster_size};
use sim::map_import::{MAX_MAP_PIXELS, MAX_MAP_RECTS};
use sim::world::{MAP_MARGIN, MAP_RESOLUTION, MAX_COORDINATE, compact};
use sim::{DVec2, Shape, StaticGeometry, World, WorldError};
use std::path::Path;

fn err_of(text: &str) -> WorldError {
    World::from_toml_str(text, "test.toml").expect_err("expected an error")
}

fn line_of(e: &WorldError) -> Option<usize> {
    match e {
        WorldError::Validation { line, .. } => *line,
        WorldError::Syntax { line, .. } => Some(*line),
        _ => None,
    }
}

/// A closed rectangular room of `w` x `h` metres with its start at (1, 1).
fn room(w: f64, h: f64, extra: &str) -> String {
    format!(
        "start = [1.0, 1.0, 0.0]\n\n[[wall]]\npoints = [[0, 0], [{w}, 0], [{w}, {h}], [0, {h}]]\nclosed = true\n{extra}"
    )
}

#[test]
fn a_wall_thickness_of_1e9_is_rejected_on_its_line() {
    let e = err_of(&room(6.0, 4.0, "thickness = 1e9\n"));
    let msg = e.to_string();
    assert_eq!(line_of(&e), Some(6), "{msg}");
    assert!(
        msg.contains("wall #1") && msg.contains("thickness"),
        "{msg}"
    );
    assert!(msg.contains("MAX_COORDINATE"), "{msg}");
}

#[test]
fn huge_box_and_disc_sizes_are_rejected_with_their_key() {
    let e = err_of(&room(
        6.0,
        4.0,
        "\n[[box]]\ncenter = [2, 2]\nsize = [1e12, 1]\n",
    ));
    assert_eq!(line_of(&e), Some(9), "{e}");
    assert!(e.to_string().contains("check its size"), "{e}");
    let e = err_of(&room(
        6.0,
        4.0,
        "\n[[circle]]\ncenter = [2, 2]\nradius = 1e300\n",
    ));
    assert_eq!(line_of(&e), Some(9), "{e}");
    assert!(e.to_string().contains("check its radius"), "{e}");
}

#[test]
fn absurd_coordinates_are_rejected_for_that_reason_with_the_line() {
    for bad in ["1e308", "-2e6", "1e7"] {
        let text = format!(
            "start = [1.0, 1.0, 0.0]\n\n[[wall]]\npoints = [[0, 0], [{bad}, 0], [6, 4], [0, 4]]\nclosed = true\n"
        );
        let e = err_of(&text);
        let msg = e.to_string();
        assert_eq!(line_of(&e), Some(4), "{msg}");
        assert!(!msg.contains("zero length"), "{msg}");
        assert!(
            msg.contains("point 2") && msg.contains("beyond the world limit"),
            "{msg}"
        );
        assert!(msg.contains(&compact(MAX_COORDINATE)), "{msg}");
        // Compact numbers, never hundreds of digits.
        assert!(msg.len() < 400, "{msg}");
    }
    let cases = [
        ("\n[[box]]\ncenter = [5e6, 2]\nsize = [1, 1]\n", "center"),
        (
            "\n[[polygon]]\npoints = [[1, 1], [2, 1], [1, 3e9]]\n",
            "point 3",
        ),
        ("\n[routes]\nfar = [[1, 1], [1, 1e300]]\n", "route `far`"),
        (
            "\n[[person]]\nradius = 0.2\npath = [[1, 1], [1e20, 1]]\nspeed = 1.0\n",
            "person #1",
        ),
        (
            "\n[[corridor]]\norigin = [1e7, 0]\nlength = 5\nwidth = 2\n",
            "origin",
        ),
    ];
    for (extra, needle) in cases {
        let e = err_of(&room(6.0, 4.0, extra));
        let msg = e.to_string();
        assert!(msg.contains(needle), "expected `{needle}` in: {msg}");
        assert!(msg.contains("beyond the world limit"), "{msg}");
        assert!(line_of(&e).is_some(), "{msg}");
    }
    let e = err_of(&room(6.0, 4.0, "").replace("start = [1.0, 1.0", "start = [1e9, 1.0"));
    assert!(e.to_string().contains("start"), "{e}");
    assert_eq!(line_of(&e), Some(1), "{e}");
}

#[test]
fn a_world_too_large_for_its_map_names_the_cell_limit_and_the_fix() {
    // 999 km x 4 m: within the coordinate limit, but its 0.05 m /map would
    // have two billion cells.
    let e = err_of(&room(999_000.0, 4.0, ""));
    let msg = e.to_string();
    assert!(msg.contains("/map"), "{msg}");
    assert!(msg.contains(&compact(MAX_RASTER_CELLS as f64)), "{msg}");
    assert!(msg.contains("make the world smaller"), "{msg}");
    assert!(msg.contains("999000 x 4.1 m"), "{msg}");
    // And a huge square room.
    let msg = err_of(&room(900_000.0, 900_000.0, "")).to_string();
    assert!(msg.contains("MAX_RASTER_CELLS"), "{msg}");
}

#[test]
fn a_500_m_square_floor_still_loads_and_rasterizes_at_map_resolution() {
    let w = World::from_toml_str(&room(500.0, 500.0, ""), "big.toml").unwrap();
    let (lo, hi) = w.geometry.bounds();
    let m = DVec2::splat(MAP_MARGIN);
    let grid = w
        .geometry
        .try_rasterize(MAP_RESOLUTION, (lo - m, hi + m))
        .unwrap();
    assert_eq!((grid.width, grid.height), (10022, 10022));
    // The walls are in the grid.
    let (i, j) = grid.cell_of(DVec2::new(250.0, 0.0)).unwrap();
    assert_eq!(grid.get(i, j), Some(100));
    let (i, j) = grid.cell_of(DVec2::new(250.0, 250.0)).unwrap();
    assert_eq!(grid.get(i, j), Some(0));
}

#[test]
fn rasterization_over_the_cell_limit_is_an_error_not_an_allocation() {
    let g = StaticGeometry::new(vec![Shape::rect(DVec2::ZERO, DVec2::splat(1.0))]);
    let bounds = (DVec2::ZERO, DVec2::new(1e6, 1e6));
    let e = g.try_rasterize(0.05, bounds).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("4e14 cells"), "{msg}");
    assert!(msg.contains("MAX_RASTER_CELLS"), "{msg}");
    // The infallible form gives an empty grid instead of allocating.
    let grid = g.rasterize(0.05, bounds);
    assert_eq!((grid.width, grid.height, grid.data.len()), (0, 0, 0));
    assert!(raster_size(0.05, (DVec2::ZERO, DVec2::splat(500.0))).is_ok());
}

#[test]
fn geometry_of_enormous_solids_builds_quickly_and_stays_exact() {
    // Without the bound the edges of this box would be split into 4e12
    // one-metre pieces.
    let big = Shape::rect(DVec2::splat(-5e11), DVec2::splat(5e11));
    let g = StaticGeometry::new(vec![big]);
    let outside = DVec2::new(-6e11, 3.0);
    let d = g.ray_cast(outside, DVec2::X, 1e13).unwrap();
    assert!((d - 1e11).abs() < 1.0, "{d}");
    assert!((g.signed_distance(DVec2::new(-6e11, 0.0)) - 1e11).abs() < 1.0);
}

/// Binary PGM header for `w` x `h` pixels followed by `data`.
fn pgm(w: usize, h: usize, data: &[u8]) -> Vec<u8> {
    let mut out = format!("P5\n{w} {h}\n255\n").into_bytes();
    out.extend_from_slice(data);
    out
}

fn load_map(dir: &Path, yaml: &str, image: &[u8]) -> Result<World, WorldError> {
    std::fs::write(dir.join("m.pgm"), image).unwrap();
    let p = dir.join("m.yaml");
    std::fs::write(&p, yaml).unwrap();
    World::load(p.to_str().unwrap())
}

#[test]
fn a_map_resolution_of_1e6_is_rejected_on_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let mut img = vec![254u8; 100 * 100];
    img[..100].fill(0);
    let e = load_map(
        dir.path(),
        "image: m.pgm\nresolution: 1e6\norigin: [0, 0, 0]\n",
        &pgm(100, 100, &img),
    )
    .unwrap_err();
    let msg = e.to_string();
    assert_eq!(line_of(&e), Some(2), "{msg}");
    assert!(msg.contains("m.yaml:2:"), "{msg}");
    assert!(
        msg.contains("1e8 x 1e8 m") && msg.contains("resolution"),
        "{msg}"
    );
}

#[test]
fn a_map_image_with_too_many_pixels_is_rejected_before_decoding() {
    let dir = tempfile::tempdir().unwrap();
    // Only the header: its size alone is refused.
    let e = load_map(
        dir.path(),
        "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
        &pgm(20_000, 20_000, &[]),
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("20000 x 20000 pixels") && msg.contains(&compact(MAX_MAP_PIXELS as f64)),
        "{msg}"
    );
    assert_eq!(line_of(&e), Some(1), "{msg}");
}

#[test]
fn a_speckled_map_with_too_many_rectangles_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    // A checkerboard: every other pixel is its own rectangle.
    let (w, h) = (2100, 2000);
    assert!(w * h / 2 > MAX_MAP_RECTS);
    let img: Vec<u8> = (0..w * h)
        .map(|k| if (k % w + k / w) % 2 == 0 { 0 } else { 254 })
        .collect();
    let msg = load_map(
        dir.path(),
        "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
        &pgm(w, h, &img),
    )
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains("MAX_MAP_RECTS") && msg.contains("speckled"),
        "{msg}"
    );
}

#[test]
fn generator_counts_name_their_limit() {
    let msg = err_of(&room(
        6.0,
        4.0,
        "\n[[office_row]]\norigin = [10, 0]\ncount = 5000\nroom_size = [4, 4]\ncorridor_width = 2\n",
    ))
    .to_string();
    assert!(msg.contains("MAX_ROOMS") && msg.contains("5000"), "{msg}");
    let msg = err_of(&room(
        6.0,
        4.0,
        "\n[[corridor]]\norigin = [10, 0]\nlength = 1000\nwidth = 2\npillar_spacing = 0.01\n",
    ))
    .to_string();
    assert!(
        msg.contains("MAX_PILLARS") && msg.contains("increase pillar_spacing"),
        "{msg}"
    );
}

#[test]
fn a_corridor_without_pillars_may_be_longer_than_ten_metres() {
    let w = World::from_toml_str(
        "[[corridor]]\nlength = 40.0\nwidth = 2.0\n",
        "corridor.toml",
    )
    .unwrap();
    let (lo, hi) = w.geometry.bounds();
    assert!(hi.x - lo.x > 40.0);
}

#[test]
fn a_render_over_the_pixel_limit_says_which_scale_fits() {
    let w = World::from_toml_str(&room(6.0, 4.0, ""), "room.toml").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let msg = w
        .render_png(&dir.path().join("x.png"), 1e4)
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("MAX_RENDER_PIXELS") && msg.contains("use at most"),
        "{msg}"
    );
    // The scale it suggests works.
    let most: f64 = msg
        .rsplit("use at most ")
        .next()
        .and_then(|s| s.split(' ').next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(most > 100.0, "{most}");
    w.render_png(&dir.path().join("y.png"), most.min(150.0))
        .unwrap();
}

#[test]
fn missing_world_files_say_why_once() {
    let msg = World::load("/nonexistent/dir/w.toml")
        .unwrap_err()
        .to_string();
    assert_eq!(msg.matches("no such").count(), 1, "{msg}");
    let e = World::load("/nonexistent/dir/w.toml").unwrap_err();
    assert!(std::error::Error::source(&e).is_none(), "{msg}");
}

#[test]
fn compact_numbers_are_short() {
    assert_eq!(compact(1e308), "1e308");
    assert_eq!(compact(4e14), "4e14");
    assert_eq!(compact(1_000_000.0), "1000000");
    assert_eq!(compact(0.05), "0.05");
    assert_eq!(compact(123.456789), "123.457");
    assert_eq!(compact(-2.5e-7), "-2.5e-7");
}

#[test]
fn a_route_segment_of_1000_km_into_a_wall_is_located_in_bounded_time() {
    // Outside the room is empty space: the first blocked point is the wall
    // near x = 6, 1000 km from the start of the segment (100 million steps of
    // 1 cm, which a fixed-step walk takes seconds to minutes to reach; the
    // bisection needs at most 64 segment queries).
    let world = World::from_toml_str(&room(6.0, 4.0, ""), "test.toml").unwrap();
    let (far, inside) = (DVec2::new(MAX_COORDINATE, 2.0), DVec2::new(3.0, 2.0));
    let route = sim::Route::new("r", vec![far, inside], false).unwrap();
    let clearance = 0.2;
    let started = std::time::Instant::now();
    let e = route
        .validate(&world, clearance)
        .expect_err("the segment crosses a wall");
    assert!(
        started.elapsed().as_secs_f64() < 0.25,
        "{:?}",
        started.elapsed()
    );
    let sim::RouteError::ThroughWall { at, .. } = e else {
        panic!("expected ThroughWall, got {e}");
    };
    // The first blocked point: blocked itself, with free space 1 mm before it.
    let g = &world.geometry;
    assert!(
        (at.y - 2.0).abs() < 1e-9 && at.x > 6.0 && at.x < 6.5,
        "{at}"
    );
    assert!(!g.is_free(at + DVec2::new(-1e-3, 0.0), clearance), "{at}");
    assert!(g.is_free(at + DVec2::new(1e-3, 0.0), clearance), "{at}");
}

#[test]
fn route_waypoints_beyond_the_coordinate_limit_are_rejected() {
    for x in [3.4028235e38, 12.0e30, 18446744073709551615.0, 2e9] {
        let e = sim::Route::new("r", vec![DVec2::new(1.0, 1.0), DVec2::new(x, 1.1)], false)
            .expect_err("far waypoint");
        let msg = e.to_string();
        assert!(
            matches!(e, sim::RouteError::OutOfRange { index: 1, .. }),
            "{msg}"
        );
        assert!(
            msg.contains("MAX_COORDINATE") && msg.contains("waypoint 1"),
            "{msg}"
        );
    }
    let text = "waypoints = [[1.0, 1.0], [12.0e30, 8.5]]\n";
    let e = sim::Route::from_toml_str(text, "far.toml").expect_err("far waypoint");
    assert!(e.to_string().contains("far.toml"), "{e}");
    assert!(
        sim::Route::new(
            "r",
            vec![DVec2::new(MAX_COORDINATE, -MAX_COORDINATE)],
            false
        )
        .is_ok()
    );
}

/// Loads the map `yaml` (with a 1 x 1 image) and returns its error message, failing unless
/// the refusal takes under a second.
fn map_error_within_a_second(dir: &Path, yaml: &str) -> String {
    let started = std::time::Instant::now();
    let e = load_map(dir, yaml, &pgm(1, 1, &[0])).unwrap_err();
    assert!(
        started.elapsed().as_secs_f64() < 1.0,
        "{:?}",
        started.elapsed()
    );
    e.to_string()
}

const MAP_HEAD: &str = "image: m.pgm\nresolution: 0.05\norigin: [-5.0, -3.0, ";

#[test]
fn a_map_yaml_larger_than_64_kib_is_rejected_before_parsing() {
    let dir = tempfile::tempdir().unwrap();
    // The fuzzer's shape: 50,000 levels of flow collections (about 300 KB).
    let yaml = format!("{MAP_HEAD}{}\n", "[{\"a\":".repeat(50_000));
    let msg = map_error_within_a_second(dir.path(), &yaml);
    assert!(
        msg.contains("m.yaml") && msg.contains("MAX_MAP_YAML_BYTES"),
        "{msg}"
    );
}

#[test]
fn map_yaml_brackets_nested_deeper_than_the_limit_are_rejected_with_their_line() {
    let dir = tempfile::tempdir().unwrap();
    // 20,000 levels fit in the size limit.
    let yaml = format!("{MAP_HEAD}{}\n", "[".repeat(20_000));
    let msg = map_error_within_a_second(dir.path(), &yaml);
    assert!(
        msg.contains("m.yaml") && msg.contains("MAX_MAP_YAML_DEPTH"),
        "{msg}"
    );
    assert!(msg.contains("line 3"), "{msg}");
    // Brackets in quoted scalars and comments do not count.
    let deep = "[".repeat(20);
    let name = format!("m{deep}.pgm");
    // A 4 m x 4 m room: occupied border, free inside.
    let img: Vec<u8> = (0..40 * 40)
        .map(|i| {
            if i % 40 == 0 || i % 40 == 39 || i / 40 == 0 || i / 40 == 39 {
                0
            } else {
                254
            }
        })
        .collect();
    std::fs::write(dir.path().join(&name), pgm(40, 40, &img)).unwrap();
    let p = dir.path().join("q.yaml");
    let yaml = format!(
        "# {deep}\nimage: '{name}'\nresolution: 0.1 # {deep}\norigin: [0.0, 0.0, 0.0]\nmode: \"trinary\" #\"{deep}\n"
    );
    std::fs::write(&p, yaml).unwrap();
    World::load(p.to_str().unwrap()).unwrap();
}

#[test]
fn a_map_image_or_map_that_is_a_device_is_refused_without_reading_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.yaml");
    std::fs::write(
        &p,
        "image: /dev/zero\nresolution: 0.05\norigin: [0, 0, 0]\n",
    )
    .unwrap();
    let e = World::load(p.to_str().unwrap()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("`/dev/zero`") && msg.contains("not a regular file"),
        "{msg}"
    );
    assert_eq!(line_of(&e), Some(1), "{msg}");
    let w = dir.path().join("w.toml");
    std::fs::write(&w, "map = \"/dev/zero\"\n").unwrap();
    let e = World::load(w.to_str().unwrap()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("`/dev/zero`") && msg.contains("not a regular file"),
        "{msg}"
    );
}

#[test]
fn a_map_image_file_over_the_byte_limit_is_refused_before_it_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.yaml");
    std::fs::write(&p, "image: big.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n").unwrap();
    // A sparse file: its size is known without writing (or reading) it.
    let big = std::fs::File::create(dir.path().join("big.pgm")).unwrap();
    big.set_len(sim::map_import::MAX_MAP_IMAGE_BYTES + 1)
        .unwrap();
    let e = World::load(p.to_str().unwrap()).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("big.pgm") && msg.contains("MAX_MAP_IMAGE_BYTES"),
        "{msg}"
    );
}
