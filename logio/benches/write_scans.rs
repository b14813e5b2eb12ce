//! Writing LaserScans (1081 beams, UTM-30LX style) to a zstd-chunked MCAP.
//!
//! A 600 s run at 40 Hz has 24,000 scans; the throughput reported here (elements = scans)
//! tells how much of a 3 s simulation budget recording takes.
//! Run: cargo bench -p logio --bench write_scans -- --measurement-time 5

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use logio::{BagCompression, BagOptions, BagWriter, Header, LaserScan, encode};

fn scan(i: u64) -> LaserScan {
    // deterministic ranges with sensor-like noise digits, some no-returns
    let mut state = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let ranges = (0..1081)
        .map(|k| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if k % 211 == 0 {
                f32::INFINITY
            } else {
                2.0 + (k as f32 * 0.01).sin().abs() * 5.0 + (state % 1000) as f32 * 3e-5
            }
        })
        .collect();
    LaserScan {
        header: Header::new(i * 25_000_000, "laser"),
        angle_min: -2.356_194_5,
        angle_max: 2.356_194_5,
        angle_increment: 0.004_363_323,
        time_increment: 1.736e-5,
        scan_time: 0.025,
        range_min: 0.1,
        range_max: 30.0,
        ranges,
        intensities: vec![],
    }
}

fn bench(c: &mut Criterion) {
    const N: u64 = 2400; // 60 s of scans per iteration
    let scans: Vec<LaserScan> = (0..N).map(scan).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.mcap");

    let mut g = c.benchmark_group("laser_scan");
    g.sample_size(10);
    g.throughput(Throughput::Elements(N));
    for (name, compression) in [
        ("write_mcap_zstd1_2400_scans", BagCompression::Zstd(1)),
        ("write_mcap_zstd3_2400_scans", BagCompression::Zstd(3)),
        ("write_mcap_uncompressed_2400_scans", BagCompression::None),
    ] {
        let opts = BagOptions {
            compression,
            ..BagOptions::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut w = BagWriter::create_with(&path, opts).unwrap();
                for (i, s) in scans.iter().enumerate() {
                    w.write("/scan", i as u64 * 25_000_000, s).unwrap();
                }
                w.finish().unwrap();
            })
        });
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        eprintln!("{name}: file size {size} bytes for {N} scans");
    }
    g.bench_function("cdr_encode_2400_scans", |b| {
        b.iter(|| {
            let mut total = 0usize;
            for s in &scans {
                total += encode(s).len();
            }
            total
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
