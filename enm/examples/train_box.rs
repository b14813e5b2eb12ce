//! Trains on the analytic box room of the tests and prints timing:
//! `cargo run --release -p enm --example train_box -- [iterations] [batch]`.

#[path = "../tests/all/common/mod.rs"]
mod common;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let iterations = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(100);
    let batch = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2048);
    let scans = common::box_room_scans(40, 7);
    let cfg = enm::TrainConfig {
        iterations,
        batch_rays: batch,
        frame_step: 1,
        ..Default::default()
    };
    let (enm, rep) = enm::train(&scans, &cfg, &mut |_| {}).expect("training");
    println!(
        "{} iterations x {} rays: {:.3} s ({:.2} ms/iteration), loss {:?}, known {:.3}",
        iterations,
        batch,
        rep.seconds,
        rep.seconds * 1e3 / iterations as f64,
        rep.final_loss,
        enm.known_fraction()
    );
}
