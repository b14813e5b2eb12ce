//! `enmbench eval-map`: unit tests of the metric definitions (the library
//! module is compiled into this test) and end-to-end runs of the binary on
//! `box_room` (simulate -> train -> eval-map).

#[allow(dead_code)]
#[path = "../../src/evalmap.rs"]
mod evalmap;

use sim::{DVec2, World};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

const BIN: &str = env!("CARGO_BIN_EXE_enmbench");

fn no_progress(_: u64) {}

// ---------------------------------------------------------------------------
// Unit tests of the definitions.

#[test]
fn psdf_ground_truth_is_the_distance_along_the_ray_to_the_hit() {
    let world = World::load("box_room").unwrap();
    let g = &world.geometry;
    // Analytic case: from (1.5, 2.0) along +x the inner face of the east wall
    // is at x = 5.95 (the box spans y 3.2..3.6, off this ray).
    let us = [0.0, 0.25, 0.5, 1.0];
    let (hit, samples) =
        evalmap::ray_samples(g, DVec2::new(1.5, 2.0), 0.0, 30.0, 0.25, &us).unwrap();
    assert!((hit - 4.45).abs() < 1e-9, "hit {hit}");
    for (s, u) in samples.iter().zip(us) {
        assert!((s.t - 0.25 * u).abs() < 1e-12);
        assert!((s.x - (5.95 - s.t)).abs() < 1e-9, "x {} t {}", s.x, s.t);
        assert!((s.y - 2.0).abs() < 1e-12);
    }
    // Independent check in many directions: casting again from each sample
    // point along the same direction meets the surface after exactly t.
    let origins = [
        DVec2::new(1.5, 2.0),
        DVec2::new(4.9, 3.0),
        DVec2::new(0.2, 0.2),
    ];
    let us = [0.0, 0.1, 0.37, 0.8, 1.0];
    let mut checked = 0;
    for o in origins {
        for k in 0..72 {
            let a = -std::f64::consts::PI + k as f64 * (std::f64::consts::TAU / 72.0);
            let Some((hit, samples)) = evalmap::ray_samples(g, o, a, 30.0, 0.25, &us) else {
                continue;
            };
            let dir = DVec2::new(libm::cos(a), libm::sin(a));
            for s in samples {
                assert!(s.t >= 0.0 && s.t <= 0.25_f64.min(hit) + 1e-12);
                assert_eq!(s.angle, a);
                let p = DVec2::new(s.x, s.y);
                if s.t > 1e-6 {
                    let again = g.ray_cast(p, dir, 30.0).unwrap();
                    assert!((again - s.t).abs() < 1e-9, "t {} recast {again}", s.t);
                    // The point is in free space, no farther from the
                    // surface than t.
                    let sd = g.signed_distance(p);
                    assert!(sd > 0.0 && sd <= s.t + 1e-9, "sdf {sd} t {}", s.t);
                }
                checked += 1;
            }
        }
    }
    assert!(checked > 1000, "{checked}");
    // A ray from 0.15 m in front of a wall: samples never pass the origin.
    let (hit, samples) = evalmap::ray_samples(
        g,
        DVec2::new(0.2, 2.0),
        std::f64::consts::PI,
        30.0,
        0.25,
        &[1.0],
    )
    .unwrap();
    assert!((hit - 0.15).abs() < 1e-9);
    assert!((samples[0].t - 0.15).abs() < 1e-9);
}

#[test]
fn mae_and_sign_on_a_hand_made_case() {
    let pred = [0.10f32, 0.20, 5.0, -0.03, 0.5];
    let exact = [0.12, 0.15, 0.10, 0.04, -0.2];
    let known = [true, true, false, true, true];
    let keep = [true, true, true, true, false];
    let st = evalmap::error_stats(&pred, &exact, &known, &keep);
    assert_eq!(st.points, 4);
    assert_eq!(st.unknown, 1);
    assert!((st.unknown_fraction - 0.25).abs() < 1e-12);
    // |0.10-0.12| + |0.20-0.15| + |-0.03-0.04| = 0.02 + 0.05 + 0.07 over 3.
    let mae = st.mae.unwrap();
    assert!((mae - 0.14 / 3.0).abs() < 1e-7, "{mae}");
    assert!((st.max.unwrap() - 0.07).abs() < 1e-7);
    // Signed: (-0.02 + 0.05 - 0.07) / 3.
    assert!((st.bias.unwrap() + 0.04 / 3.0).abs() < 1e-7);
    assert!((st.median.unwrap() - 0.05).abs() < 1e-7);
    // Nothing known: no MAE.
    let none = evalmap::error_stats(&pred, &exact, &[false; 5], &keep);
    assert_eq!(none.mae, None);
    assert_eq!(none.unknown, 4);
    // Signs: points 0, 1 agree, 3 disagrees, 2 unknown, 4 dropped.
    let sg = evalmap::sign_stats(&pred, &exact, &known, &keep);
    assert_eq!((sg.points, sg.correct), (3, 2));
    assert!((sg.accuracy.unwrap() - 2.0 / 3.0).abs() < 1e-12);
    // Point 4 kept: predicted free inside a solid is wrong.
    let sg = evalmap::sign_stats(&pred, &exact, &known, &[true; 5]);
    assert_eq!((sg.points, sg.correct), (4, 2));
}

#[test]
fn band_points_are_near_surfaces_exact_and_seeded() {
    let world = World::load("box_room").unwrap();
    let g = &world.geometry;
    let b = g.bounds();
    let a = evalmap::sample_band_points(g, b, 0.25, 3000, 7, &no_progress);
    assert_eq!(a.xs.len(), 3000);
    for i in 0..a.xs.len() {
        let p = DVec2::new(a.xs[i] as f64, a.ys[i] as f64);
        assert!(p.x >= b.0.x && p.x <= b.1.x && p.y >= b.0.y && p.y <= b.1.y);
        let brute = g.signed_distance_brute_force(p);
        assert!((a.exact[i] - brute).abs() < 1e-9);
        assert!(a.exact[i].abs() <= 0.25);
    }
    // Both sides occur (walls are 0.1 m thick).
    assert!(a.exact.iter().any(|s| *s > 0.0) && a.exact.iter().any(|s| *s < 0.0));
    let again = evalmap::sample_band_points(g, b, 0.25, 3000, 7, &no_progress);
    assert_eq!(a.xs, again.xs);
    assert_eq!(a.ys, again.ys);
    let other = evalmap::sample_band_points(g, b, 0.25, 3000, 8, &no_progress);
    assert_ne!(a.xs, other.xs);
    // The band's share of the candidates matches its area: the room's walls
    // (0.1 m thick, 6 x 4 m centre lines) and the box, each with a 0.25 m
    // band on both sides, computed on a fine grid as the reference.
    let step = 0.01;
    let (nx, ny) = (
        ((b.1.x - b.0.x) / step) as usize,
        ((b.1.y - b.0.y) / step) as usize,
    );
    let mut inside = 0usize;
    for j in 0..ny {
        for i in 0..nx {
            let p = b.0 + DVec2::new((i as f64 + 0.5) * step, (j as f64 + 0.5) * step);
            if g.signed_distance_brute_force(p).abs() <= 0.25 {
                inside += 1;
            }
        }
    }
    let grid_share = inside as f64 / (nx * ny) as f64;
    let drawn_share = 3000.0 / a.candidates as f64;
    // `candidates` counts whole batches, so the drawn share is a lower bound.
    assert!(
        drawn_share <= grid_share * 1.05,
        "{drawn_share} vs {grid_share}"
    );
    let big = evalmap::sample_band_points(g, b, 0.25, 200_000, 1, &no_progress);
    let share = 200_000.0 / big.candidates as f64;
    assert!(
        (share - grid_share).abs() < 0.1 * grid_share,
        "{share} vs {grid_share}"
    );
}

#[test]
fn view_quality_sees_faces_and_not_what_is_occluded() {
    let world = World::load("box_room").unwrap();
    let g = &world.geometry;
    // A point 0.1 m in front of the west wall (x = 0.15), and one 5 cm in
    // front of the east wall right behind the box (x 5.1..5.7, y 3.2..3.6).
    let pts = evalmap::BandPoints {
        xs: vec![0.15, 5.9],
        ys: vec![2.0, 3.4],
        exact: vec![
            g.signed_distance(DVec2::new(0.15, 2.0)),
            g.signed_distance(DVec2::new(5.9, 3.4)),
        ],
        ..Default::default()
    };
    // Seen head-on from (3, 2): cos of incidence 1.
    let v = evalmap::view_quality(g, &[DVec2::new(3.0, 2.0)], &pts, 30.0, &no_progress);
    assert!((v[0].unwrap() - 1.0).abs() < 1e-6, "{v:?}");
    // The wall behind the box: hidden from (3, 3.4) (the box is in the way),
    // seen at a grazing angle from (5.5, 1.0), past the box's corner.
    let v = evalmap::view_quality(g, &[DVec2::new(3.0, 3.4)], &pts, 30.0, &no_progress);
    assert!(v[1].is_none(), "{v:?}");
    let v = evalmap::view_quality(g, &[DVec2::new(5.5, 1.0)], &pts, 30.0, &no_progress);
    let want = 0.45 / (0.45f64 * 0.45 + 2.4 * 2.4).sqrt();
    assert!((v[1].unwrap() - want).abs() < 1e-4, "{v:?} vs {want}");
    // Facing away from the surface: not seen.
    let v = evalmap::view_quality(g, &[DVec2::new(-1.0, 2.0)], &pts, 30.0, &no_progress);
    assert!(v[0].is_none(), "{v:?}");
    // At 60 degrees incidence: cos 0.5.
    let from = DVec2::new(0.15 - 0.1 + 1.0, 2.0 + 3f64.sqrt());
    let v = evalmap::view_quality(g, &[from], &pts, 30.0, &no_progress);
    assert!((v[0].unwrap() - 0.5).abs() < 1e-3, "{v:?}");
    // Out of range: not seen.
    let v = evalmap::view_quality(g, &[DVec2::new(3.0, 2.0)], &pts, 1.0, &no_progress);
    assert!(v[0].is_none());
}

#[test]
fn colour_maps_are_anchored() {
    assert_eq!(evalmap::diverging(0.0, 1.0), [255, 255, 255]);
    assert_eq!(evalmap::diverging(2.0, 1.0), evalmap::diverging(1.0, 1.0));
    assert_eq!(evalmap::diverging(-5.0, 1.0), evalmap::diverging(-1.0, 1.0));
    assert_ne!(evalmap::diverging(0.5, 1.0), evalmap::diverging(-0.5, 1.0));
    assert_eq!(evalmap::sequential(1.0, 0.1), evalmap::sequential(0.1, 0.1));
    assert_ne!(
        evalmap::sequential(0.0, 0.1),
        evalmap::sequential(0.05, 0.1)
    );
}

// ---------------------------------------------------------------------------
// End to end.

fn run(args: &[&str], threads: Option<usize>) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.args(args);
    if let Some(t) = threads {
        cmd.env("RAYON_NUM_THREADS", t.to_string());
    }
    cmd.output().expect("running enmbench")
}

fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed:\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn work_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("eval_map_test");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A box_room model trained once for all tests of this file (~6 s).
fn box_room_model() -> &'static Path {
    static MODEL: OnceLock<PathBuf> = OnceLock::new();
    MODEL.get_or_init(|| {
        let d = work_dir();
        let mcap = d.join("box.mcap");
        let model = d.join("box.enm.safetensors");
        let out = run(
            &[
                "simulate",
                "--world",
                "box_room",
                "--duration",
                "60",
                "--seed",
                "1",
                "--out",
                mcap.to_str().unwrap(),
            ],
            None,
        );
        ok(&out, "simulate");
        let out = run(
            &[
                "train",
                "--input",
                mcap.to_str().unwrap(),
                "--out",
                model.to_str().unwrap(),
                "--iterations",
                "400",
                "--frame-step",
                "5",
            ],
            None,
        );
        ok(&out, "train");
        model
    })
}

fn eval(model: &Path, out_dir: &Path, seed: u64, threads: Option<usize>) -> serde_json::Value {
    let out = run(
        &[
            "eval-map",
            "--model",
            model.to_str().unwrap(),
            "--world",
            "box_room",
            "--out",
            out_dir.to_str().unwrap(),
            "--seed",
            &seed.to_string(),
        ],
        threads,
    );
    ok(&out, "eval-map");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("SDF MAE"), "{stdout}");
    assert!(stdout.contains("baked map"), "{stdout}");
    let text = std::fs::read_to_string(out_dir.join("eval-map.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// The report without the timing figures (throughput, seconds).
fn metrics_only(v: &serde_json::Value) -> serde_json::Value {
    let mut r = v["report"].clone();
    r.as_object_mut().unwrap().remove("queries_per_second");
    r["baked"].as_object_mut().unwrap().remove("bake_s");
    r
}

#[test]
fn box_room_map_quality_end_to_end() {
    let model = box_room_model();
    let out_dir = work_dir().join("eval");
    let _ = std::fs::remove_dir_all(&out_dir);
    let v = eval(model, &out_dir, 0, None);
    let r = &v["report"];
    let sdf_mae = r["sdf_mae_cm"].as_f64().unwrap();
    let sign = r["sign_accuracy"].as_f64().unwrap();
    let psdf_mae = r["psdf_mae_cm"].as_f64().unwrap();
    // Issue 3: a short box_room run reaches an SDF MAE below 3 cm near walls.
    assert!(sdf_mae > 0.0 && sdf_mae < 3.0, "SDF MAE {sdf_mae} cm");
    assert!(sign > 0.97, "sign accuracy {sign}");
    assert!(psdf_mae > 0.0 && psdf_mae < 5.0, "PSDF MAE {psdf_mae} cm");
    // The room is mapped: almost every band point is known.
    assert!(r["sdf_unknown_fraction"].as_f64().unwrap() < 0.05);
    // The headline is the free side's MAE, in centimetres.
    let free = r["sdf"]["free_side"]["mae"].as_f64().unwrap();
    assert!((100.0 * free - sdf_mae).abs() < 1e-9);
    assert!(r["sdf"]["free_side"]["points"].as_u64().unwrap() > 50_000);
    // Sizes: the file holds at least the f32 parameters.
    let params = r["param_count"].as_u64().unwrap();
    let file_kb = r["model_file_kb"].as_f64().unwrap();
    let bytes = std::fs::metadata(model).unwrap().len();
    assert!((file_kb - bytes as f64 / 1024.0).abs() < 1e-9);
    assert!(bytes >= 4 * params);
    assert!(r["queries_per_second"].as_f64().unwrap() > 0.0);
    // The baked map, on the same samples, is within a centimetre of the
    // network's errors and differs from the network by millimetres.
    let b = &r["baked"];
    let (bs, bp) = (
        b["sdf_mae_cm"].as_f64().unwrap(),
        b["psdf_mae_cm"].as_f64().unwrap(),
    );
    assert!(bs > 0.0 && bs < sdf_mae + 1.0, "baked SDF MAE {bs} cm");
    assert!(bp > 0.0 && bp < psdf_mae + 1.0, "baked PSDF MAE {bp} cm");
    let net = &b["against_network"];
    assert!(net["sdf_mean_m"].as_f64().unwrap() < 0.01, "{net}");
    assert!(net["psdf_mean_m"].as_f64().unwrap() < 0.01, "{net}");
    assert!(b["bytes"].as_u64().unwrap() > 0);
    // Images exist, decode, and have the raster's size (box_room is
    // 6.1 x 4.1 m at 2 cm per pixel).
    let (w, h) = (
        r["image_size"][0].as_u64().unwrap() as u32,
        r["image_size"][1].as_u64().unwrap() as u32,
    );
    assert_eq!((w, h), (305, 205));
    for name in [
        evalmap::IMAGE_PRED,
        evalmap::IMAGE_EXACT,
        evalmap::IMAGE_ERROR,
    ] {
        let img = image::open(out_dir.join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .to_rgb8();
        assert_eq!(img.dimensions(), (w, h), "{name}");
        // Not a blank image: several colours.
        let first = *img.get_pixel(0, 0);
        assert!(img.pixels().any(|p| *p != first), "{name} is uniform");
    }
    // The exact image shows the zero level (black) where the walls are: the
    // inner face of the west wall, x = 0.05 m, lies between columns 4 and 5
    // (pixel centres at -0.05 + (c + 0.5) * 0.02 m).
    let exact = image::open(out_dir.join(evalmap::IMAGE_EXACT))
        .unwrap()
        .to_rgb8();
    let row = h / 2;
    let black: Vec<u32> = (0..20)
        .filter(|&c| *exact.get_pixel(c, row) == image::Rgb([0, 0, 0]))
        .collect();
    assert!(black.iter().any(|c| (4..=5).contains(c)), "{black:?}");
}

#[test]
fn eval_map_is_deterministic_for_a_seed_and_thread_count() {
    let model = box_room_model();
    let a = eval(model, &work_dir().join("det_a"), 3, Some(1));
    let b = eval(model, &work_dir().join("det_b"), 3, Some(2));
    assert_eq!(metrics_only(&a), metrics_only(&b));
    let c = eval(model, &work_dir().join("det_c"), 4, Some(2));
    assert_ne!(
        a["report"]["sdf"]["free_side"]["mae"],
        c["report"]["sdf"]["free_side"]["mae"]
    );
}

#[test]
fn bad_inputs_give_clear_errors() {
    let d = work_dir();
    let missing = d.join("no_such_model.enm.safetensors");
    let out = run(
        &[
            "eval-map",
            "--model",
            missing.to_str().unwrap(),
            "--world",
            "box_room",
            "--out",
            d.join("bad1").to_str().unwrap(),
        ],
        None,
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("does not exist") && err.contains("enmbench train"),
        "{err}"
    );

    let garbage = d.join("garbage.enm.safetensors");
    std::fs::write(&garbage, b"this is not a model").unwrap();
    let out = run(
        &[
            "eval-map",
            "--model",
            garbage.to_str().unwrap(),
            "--world",
            "box_room",
            "--out",
            d.join("bad2").to_str().unwrap(),
        ],
        None,
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a safetensors"), "{err}");

    let model = box_room_model();
    let out = run(
        &[
            "eval-map",
            "--model",
            model.to_str().unwrap(),
            "--world",
            "no_such_world",
            "--out",
            d.join("bad3").to_str().unwrap(),
        ],
        None,
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown world") && err.contains("box_room"),
        "{err}"
    );
}
