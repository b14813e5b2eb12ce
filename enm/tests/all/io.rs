//! safetensors save/load: bit-exact round trip and clear errors.

use crate::common;

use enm::{Enm, EnmError, ModelConfig};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;

fn model() -> Enm {
    let net = common::random_network(11, 25, 18, 0.3);
    Enm::from_network(
        ModelConfig::default(),
        net,
        "{\"iterations\":5}".into(),
        "abc123".into(),
    )
}

fn all_bits(e: &Enm) -> Vec<u32> {
    let n = e.network();
    let mut v: Vec<u32> = n.features.iter().map(|x| x.to_bits()).collect();
    for l in n.layers() {
        v.extend(l.w.iter().chain(&l.b).map(|x| x.to_bits()));
    }
    v
}

#[test]
fn round_trip_is_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.enm.safetensors");
    let a = model();
    a.save(&path).unwrap();
    let b = Enm::load(&path).unwrap();
    assert_eq!(all_bits(&a), all_bits(&b));
    assert_eq!(a.network().geom, b.network().geom);
    assert_eq!(a.bounds(), b.bounds());
    assert_eq!(b.recipe_json(), "{\"iterations\":5}");
    assert_eq!(b.data_hash(), "abc123");
    let (xs, ys): (Vec<f32>, Vec<f32>) = (0..500)
        .map(|i| (-1.0 + i as f32 * 0.005, -0.5 + (i % 17) as f32 * 0.1))
        .unzip();
    let mut sa = vec![0.0; 500];
    let mut sb = vec![0.0; 500];
    a.sdf_batch(&xs, &ys, &mut sa);
    b.sdf_batch(&xs, &ys, &mut sb);
    assert_eq!(sa, sb);
    // No temporary file left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    // Names and layout PyTorch code relies on.
    let bytes = std::fs::read(&path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    assert_eq!(st.tensor("grid.features").unwrap().shape(), &[18, 25, 4]);
    assert_eq!(st.tensor("sdf.0.weight").unwrap().shape(), &[4, 4]);
    assert_eq!(st.tensor("psdf.0.weight").unwrap().shape(), &[22, 22]);
    assert_eq!(st.tensor("psdf.head.weight").unwrap().shape(), &[1, 22]);
    assert_eq!(st.tensor("sdf.head.bias").unwrap().shape(), &[1]);
}

/// Rewrites a saved model with `edit` applied to its tensors and metadata.
fn rewrite(
    src: &std::path::Path,
    dst: &std::path::Path,
    edit: impl Fn(&mut Vec<(String, Vec<usize>, Vec<u8>)>, &mut HashMap<String, String>),
) {
    let bytes = std::fs::read(src).unwrap();
    let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta = header.metadata().clone().unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut t: Vec<(String, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.shape().to_vec(), v.data().to_vec()))
        .collect();
    edit(&mut t, &mut meta);
    let views: Vec<(String, TensorView)> = t
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), d).unwrap(),
            )
        })
        .collect();
    std::fs::write(dst, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
}

#[test]
fn bad_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    model().save(&good).unwrap();
    let bad = dir.path().join("bad.safetensors");

    std::fs::write(&bad, b"this is not a model at all").unwrap();
    let e = Enm::load(&bad).unwrap_err();
    assert!(matches!(e, EnmError::NotSafetensors { .. }), "{e}");
    assert!(e.to_string().contains("not a safetensors"));

    std::fs::write(&bad, []).unwrap();
    assert!(matches!(
        Enm::load(&bad).unwrap_err(),
        EnmError::NotSafetensors { .. }
    ));

    let e = Enm::load(dir.path().join("missing.safetensors")).unwrap_err();
    assert!(matches!(e, EnmError::Io { .. }), "{e}");

    rewrite(&good, &bad, |t, _| {
        let w = t.iter_mut().find(|x| x.0 == "sdf.1.weight").unwrap();
        w.1 = vec![2, 8];
    });
    let e = Enm::load(&bad).unwrap_err();
    assert!(
        matches!(&e, EnmError::BadTensor { name, .. } if name == "sdf.1.weight"),
        "{e}"
    );
    assert!(e.to_string().contains("expected F32 [4, 4]"), "{e}");

    rewrite(&good, &bad, |t, _| {
        let w = t.iter_mut().find(|x| x.0 == "grid.features").unwrap();
        w.1 = vec![18, 50, 2];
    });
    let e = Enm::load(&bad).unwrap_err();
    assert!(
        matches!(&e, EnmError::BadTensor { name, .. } if name == "grid.features"),
        "{e}"
    );

    rewrite(&good, &bad, |t, _| t.retain(|x| x.0 != "psdf.head.bias"));
    let e = Enm::load(&bad).unwrap_err();
    assert!(
        matches!(&e, EnmError::MissingTensor { name, .. } if name == "psdf.head.bias"),
        "{e}"
    );

    rewrite(&good, &bad, |_, m| {
        m.insert("format_version".into(), "99".into());
    });
    let e = Enm::load(&bad).unwrap_err();
    assert!(
        matches!(&e, EnmError::FormatVersion { found: Some(v), .. } if v == "99"),
        "{e}"
    );

    rewrite(&good, &bad, |_, m| {
        m.remove("grid.resolution");
    });
    let e = Enm::load(&bad).unwrap_err();
    assert!(
        matches!(&e, EnmError::BadMetadata { key, .. } if key == "grid.resolution"),
        "{e}"
    );

    rewrite(&good, &bad, |_, m| {
        m.insert("model_config".into(), "{not json".into());
    });
    let e = Enm::load(&bad).unwrap_err();
    assert!(
        matches!(&e, EnmError::BadMetadata { key, .. } if key == "model_config"),
        "{e}"
    );
}

/// The same model saved twice gives the same bytes (the header's metadata
/// keys are written in sorted order, not in hash-map order).
#[test]
fn saving_is_byte_for_byte_repeatable() {
    let dir = tempfile::tempdir().unwrap();
    let a = model();
    let mut files = Vec::new();
    for k in 0..4 {
        let path = dir.path().join(format!("m{k}.enm.safetensors"));
        a.save(&path).unwrap();
        files.push(std::fs::read(&path).unwrap());
        assert_eq!(all_bits(&Enm::load(&path).unwrap()), all_bits(&a));
    }
    for f in &files[1..] {
        assert!(f == &files[0], "saved files differ");
    }
    // The header's keys are in sorted order.
    let n = u64::from_le_bytes(files[0][..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&files[0][8..8 + n]).unwrap();
    let meta = header.find("\"__metadata__\"").unwrap();
    let format = header.find("\"format\"").unwrap();
    let origin = header.find("\"grid.origin\"").unwrap();
    assert!(meta < format && format < origin, "{header}");
}

/// Loads `bad` and returns the error and its message (which must name the file).
fn load_err(bad: &std::path::Path) -> (EnmError, String) {
    let e = Enm::load(bad).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains(&bad.display().to_string()), "{msg}");
    (e, msg)
}

fn set_f32(t: &mut [(String, Vec<usize>, Vec<u8>)], name: &str, index: usize, v: f32) {
    let w = t.iter_mut().find(|x| x.0 == name).unwrap();
    w.2[index * 4..index * 4 + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn non_finite_weights_are_rejected_naming_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    model().save(&good).unwrap();
    let bad = dir.path().join("bad.safetensors");
    for (name, index, v) in [
        ("sdf.0.weight", 3, f32::NAN),
        ("psdf.head.bias", 0, f32::INFINITY),
        ("grid.features", 77, f32::NEG_INFINITY),
    ] {
        rewrite(&good, &bad, |t, _| set_f32(t, name, index, v));
        let (e, msg) = load_err(&bad);
        assert!(
            matches!(&e, EnmError::BadTensor { name: n, .. } if n == name),
            "{msg}"
        );
        assert!(
            msg.contains("non-finite") && msg.contains(&format!("element {index}")),
            "{msg}"
        );
    }
}

#[test]
fn metadata_that_contradicts_the_tensors_is_rejected_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.safetensors");
    model().save(&good).unwrap();
    let bad = dir.path().join("bad.safetensors");
    let config_with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut c = serde_json::to_value(ModelConfig::default()).unwrap();
        edit(&mut c);
        c.to_string()
    };
    let cases: Vec<(&str, String, &str)> = vec![
        ("grid.shape", "[18, 26, 4]".into(), "grid.shape"),
        ("grid.origin", "[5.0, -0.5]".into(), "grid.origin"),
        ("pe_bands", "3".into(), "pe_bands"),
        (
            "layer_sizes",
            r#"{"sdf":[[4,4],[4,4],[4,1]],"psdf":[[22,22],[22,1]]}"#.into(),
            "layer_sizes",
        ),
        (
            "model_config",
            config_with(&|c| c["grid_res"] = serde_json::json!(0.2)),
            "grid.resolution",
        ),
        (
            "model_config",
            config_with(&|c| c["sdf_layers"] = serde_json::json!(1_000_000_000u64)),
            "model_config",
        ),
    ];
    for (key, value, blamed) in cases {
        rewrite(&good, &bad, |_, m| {
            m.insert(key.into(), value.clone());
        });
        let (e, msg) = load_err(&bad);
        assert!(
            matches!(&e, EnmError::BadMetadata { key: k, .. } if k == blamed),
            "{key} = {value}: {msg}"
        );
    }
    // A grid that does not cover the bounds the configuration names.
    rewrite(&good, &bad, |_, m| {
        m.insert(
            "model_config".into(),
            config_with(&|c| c["bounds"] = serde_json::json!([-1.0, -0.5, 10.0, 10.0])),
        );
    });
    let (e, msg) = load_err(&bad);
    assert!(
        matches!(&e, EnmError::BadTensor { name, .. } if name == "grid.features"),
        "{msg}"
    );
    assert!(msg.contains("bounds"), "{msg}");
    // The matching bounds load: the model's grid is 25 x 18 corners from (-1, -0.5).
    rewrite(&good, &bad, |_, m| {
        m.insert(
            "model_config".into(),
            config_with(&|c| c["bounds"] = serde_json::json!([-1.0, -0.5, 1.35, 1.15])),
        );
    });
    Enm::load(&bad).unwrap();
}
