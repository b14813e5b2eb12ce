//! `enmbench world generate`: a family's world file from the command line,
//! the same bytes for the same seed, loadable by `world` and driven by
//! `simulate` without a collision; bad parameters are refused by name.

mod common;

use common::{assert_refused, enmbench, read_json, s, text};

#[test]
fn a_generated_world_is_described_rendered_and_driven() {
    let dir = tempfile::tempdir().unwrap();
    for family in ["offices", "hotel", "warehouse", "hall", "corridor"] {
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
