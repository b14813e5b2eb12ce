//! `enmbench world generate`: a family's world file from the command line,
//! the same bytes for the same seed, loadable by `world` and driven by
//! `simulate` without a collision; bad parameters are refused by name.

use crate::common;

use common::{assert_refused, enmbench, python, python_with, read_json, s, text};

#[test]
fn a_generated_world_is_described_rendered_and_driven() {
    let dir = tempfile::tempdir().unwrap();
    for family in ["offices", "hotel", "warehouse", "hall", "corridor", "rooms"] {
        let generate = |seed: &str, out: &std::path::Path, extra: &[&str]| {
            let mut a = vec![
                "world",
                "generate",
                "--family",
                family,
                "--seed",
                seed,
                "--landmarks",
                "2",
                "--variation",
                "0.3",
                "--clutter",
                "2",
                "--out",
                s(out),
            ];
            a.extend_from_slice(extra);
            enmbench(&a)
        };
        let out = dir.path().join(format!("{family}.toml"));
        let png = dir.path().join(format!("{family}.png"));
        let o = generate("7", &out, &["--png", s(&png)]);
        assert!(o.status.success(), "{}", text(&o));
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("look-alike places"), "{stdout}");
        assert!(std::fs::metadata(&png).unwrap().len() > 0);
        let first = std::fs::read(&out).unwrap();
        // The same seed gives the same bytes; another seed does not.
        let again = dir.path().join("again.toml");
        assert!(generate("7", &again, &[]).status.success());
        assert_eq!(std::fs::read(&again).unwrap(), first, "{family}");
        assert!(generate("8", &again, &[]).status.success());
        assert_ne!(std::fs::read(&again).unwrap(), first, "{family}");
        // `world` reads it; the robot drives its mapping route.
        let o = enmbench(&["world", s(&out)]);
        assert!(o.status.success(), "{}", text(&o));
        let bag = dir.path().join(format!("{family}.mcap"));
        let o = enmbench(&[
            "simulate",
            "--world",
            s(&out),
            "--route",
            "mapping",
            "--duration",
            "20",
            "--out",
            s(&bag),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let summary = read_json(&dir.path().join(format!("{family}.summary.json")));
        assert_eq!(summary["collisions"], 0, "{family}: {summary}");
    }
}

/// Reads a map_server map with PyYAML and Pillow (not our reader) and
/// prints: width height resolution origin_x origin_y, the set of pixel
/// values, and the pixel values at the map points given as x,y arguments.
const READ_MAP: &str = r#"
import os, sys, yaml
from PIL import Image
meta = yaml.safe_load(open(sys.argv[1]))
img = Image.open(os.path.join(os.path.dirname(sys.argv[1]), meta["image"]))
w, h = img.size
res = meta["resolution"]
ox, oy = meta["origin"][0], meta["origin"][1]
print(w, h, res, ox, oy, meta["mode"], meta["negate"])
print(sorted(set(img.getdata())))
for a in sys.argv[2:]:
    x, y = map(float, a.split(","))
    i, j = int((x - ox) / res), h - 1 - int((y - oy) / res)
    print(img.getpixel((i, j)))
"#;

#[test]
fn a_generated_world_is_also_written_as_a_map_server_map() {
    if !python_with("yaml, PIL") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (toml, yaml) = (dir.path().join("w.toml"), dir.path().join("w.yaml"));
    let o = enmbench(&[
        "world",
        "generate",
        "--family",
        "hall",
        "--rooms",
        "3",
        "--seed",
        "4",
        "--out",
        s(&toml),
        "--map-yaml",
        s(&yaml),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // The rim of a pillar of the 3-column hall (radius 0.25 m at (3 m,
    // 3 m)) is occupied, the lane at y = 1 m between the wall and the
    // pillars is free, outside the outer wall is unknown.
    let out = python(READ_MAP, &[s(&yaml), "3.0,2.77", "6.0,1.0", "-0.2,-0.2"]);
    let lines: Vec<&str> = out.lines().collect();
    let head: Vec<&str> = lines[0].split(' ').collect();
    assert_eq!(head[2], "0.05", "{out}");
    assert_eq!(&head[5..], ["trinary", "0"], "{out}");
    assert_eq!(lines[1], "[0, 205, 254]", "{out}");
    assert_eq!(&lines[2..], ["0", "254", "205"], "{out}");
    // Our own reader loads it as a world too.
    let o = enmbench(&["world", s(&yaml)]);
    assert!(o.status.success(), "{}", text(&o));
    // An existing world exports the same way; the output must be a .yaml.
    let o = enmbench(&[
        "world",
        "box_room",
        "--map-yaml",
        s(&dir.path().join("b.yaml")),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(dir.path().join("b.pgm").is_file());
    assert_refused(
        &enmbench(&[
            "world",
            "box_room",
            "--map-yaml",
            s(&dir.path().join("b.png")),
        ]),
        ".yaml",
    );
}

#[test]
fn bad_generator_parameters_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w.toml");
    let run = |extra: &[&str]| {
        let mut a = vec!["world", "generate", "--out", s(&out)];
        a.extend_from_slice(extra);
        enmbench(&a)
    };
    assert_refused(
        &run(&["--family", "offices", "--variation", "2"]),
        "variation",
    );
    assert_refused(&run(&["--family", "hall", "--rooms", "0"]), "units");
    assert_refused(
        &run(&["--family", "corridor", "--rooms", "3", "--landmarks", "5"]),
        "landmarks",
    );
    let o = run(&["--family", "castle"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(common::stderr(&o).contains("offices, hotel, warehouse, hall, corridor"));
    assert!(!out.exists(), "a refused run wrote its output");
}
