//! `enmbench bench --quick`: every figure of the benchmark is measured and
//! written as JSON (the quick run only shows that each part runs; speed
//! figures belong to the full benchmark, not to a test).

use std::process::Command;

#[test]
fn the_quick_benchmark_writes_every_figure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let o = Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(["bench", "--quick", "--out", out.to_str().unwrap()])
        .env("ENMBENCH_CACHE", dir.path().join("cache"))
        .output()
        .expect("run enmbench");
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("FMA peak"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let positive = |p: &str| {
        let x = v.pointer(p).and_then(|x| x.as_f64());
        assert!(
            x.is_some_and(|x| x > 0.0 && x.is_finite()),
            "{p}: {x:?} in {v:#}"
        );
    };
    if std::arch::is_x86_feature_detected!("avx2") {
        positive("/machine/fma_peak_gflops/avx2_gflops");
        // The query is timed on each instruction set from AVX2 up.
        positive("/enm_queries/network_per_s_by_simd_level/avx2");
    }
    let level = v
        .pointer("/enm_queries/simd_level")
        .and_then(|l| l.as_str());
    if enm::lane::detected_simd_level() == enm::lane::SimdLevel::Avx512 {
        assert_eq!(level, Some("Avx512"));
        positive("/enm_queries/network_per_s_by_simd_level/avx512");
        assert!(stdout.contains("avx512"), "{stdout}");
    } else {
        assert!(
            v.pointer("/enm_queries/network_per_s_by_simd_level/avx512")
                .is_none()
        );
    }
    positive("/simulation/x_real_time");
    positive("/simulation/rays_per_s");
    // The median of the plan's repeats (two in the quick run).
    assert_eq!(
        v.pointer("/simulation/runs").and_then(|r| r.as_u64()),
        Some(2)
    );
    assert_eq!(
        v.pointer("/simulation/beams").and_then(|b| b.as_u64()),
        Some(1081)
    );
    positive("/training/seconds");
    // The paper's recipe and, in the same run, the default: the Eikonal
    // term on every second surface sample.
    positive("/training_eikonal_stride_2/seconds");
    for (key, stride) in [("training", 1), ("training_eikonal_stride_2", 2)] {
        assert_eq!(
            v.pointer(&format!("/{key}/eikonal_stride"))
                .and_then(|s| s.as_u64()),
            Some(stride)
        );
        // The quick plan trains each recipe once: the figure is that run.
        let runs = v
            .pointer(&format!("/{key}/runs_s"))
            .and_then(|r| r.as_array());
        let runs: Vec<f64> = runs.unwrap().iter().map(|r| r.as_f64().unwrap()).collect();
        assert_eq!(runs.len(), 1, "{key}");
        assert_eq!(
            v.pointer(&format!("/{key}/seconds"))
                .and_then(|s| s.as_f64()),
            Some(runs[0])
        );
    }
    assert!(stdout.contains("(median of 1: "), "{stdout}");
    assert!(
        stdout.contains("Eikonal stride 1, the paper's recipe"),
        "{stdout}"
    );
    assert!(
        stdout.contains("Eikonal stride 2, the default)"),
        "{stdout}"
    );
    positive("/enm_queries/network_per_s");
    positive("/enm_queries/network_truncated_1m_per_s");
    // The baked map beside the network, on the same queries.
    positive("/enm_queries/baked/per_s");
    positive("/enm_queries/baked/truncated_1m_per_s");
    positive("/enm_queries/baked/speedup_over_network");
    positive("/enm_queries/baked/bytes");
    for e in ["sdf_mean_m", "sdf_max_m", "psdf_mean_m", "psdf_max_m"] {
        positive(&format!("/enm_queries/baked/error_against_network/{e}"));
    }
    assert!(stdout.contains("baked ENM"), "{stdout}");
    for model in ["enm", "enm_network", "likelihood_field"] {
        for f in [
            "global_first_hz",
            "global_steady_hz",
            "tracking_hz",
            "search_hz",
            "search_scans_hz",
        ] {
            positive(&format!("/filter/{model}/{f}"));
        }
        positive(&format!("/filter/{model}/global_particles"));
        positive(&format!("/filter/{model}/search_particles_median"));
    }
    positive("/filter/enm/global_steady_paper_equivalent_share_of_peak");
    // The ENM search is sparse (an update per 4 cm or 4 deg): it keeps up
    // with more scans than it weighs.
    let count = |p: &str| v.pointer(p).and_then(|x| x.as_u64()).unwrap_or(0);
    assert!(
        count("/filter/enm/search_scans") > count("/filter/enm/search_updates"),
        "{} scans for {} updates",
        count("/filter/enm/search_scans"),
        count("/filter/enm/search_updates")
    );
}
