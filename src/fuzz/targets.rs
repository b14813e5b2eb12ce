//! The fuzz targets: one per file reader, each calling the function the CLI
//! calls on bytes written to a scratch directory.

use crate::dataset::{DatasetOptions, load as load_dataset};
use crate::logs::{laser_mount, read_pose_track, read_scans};
use crate::scenario::suite;
use clap::ValueEnum;
use logio::msg::same_type_name;
use logio::{BagReader, LaserScan, OccupancyGrid, Odometry, TFMessage};
use mcl::enm::Enm;
use sim::World;
use std::path::Path;

/// A reader under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Target {
    /// World TOML (`sim::World::load` on a `.toml` file).
    World,
    /// `map_server` map: a YAML file and its PGM image (`sim::World::load` on a `.yaml`).
    Map,
    /// Scenario TOML (`scenario::suite::load` on a `.toml` file).
    Scenario,
    /// ROS 2 MCAP log: open, iterate and decode every LaserScan, Odometry, TFMessage and
    /// OccupancyGrid, then read scans, pose tracks and the laser mount as `train` does.
    Mcap,
    /// rosbag2 SQLite bag (`.db3`): what `localize`, `train` and `export` read of it, as for
    /// MCAP.
    Db3,
    /// rosbag2 directory: `metadata.yaml` and the MCAP file it lists (`bag_0.mcap`), read
    /// as for MCAP.
    Rosbag2,
    /// ENM-MCL JSON dataset (`dataset::load` on a `.json` file, as `train` reads it).
    EnmJson,
    /// ENM model in safetensors (`enm::Enm::load`, then a few queries).
    Model,
    /// TUM trajectory (`logio::tum::load_tum`).
    Tum,
    /// Harness self-test (panics, aborts, runs out of memory, overflows its stack or
    /// hangs on inputs that start with PANIC, ABORT, OOM, DEEP or HANG).
    #[value(hide = true)]
    Selftest,
}

/// How the mutator treats one file of an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartKind {
    /// Text (TOML, YAML, JSON, TUM): token-aware and byte mutations.
    Text,
    /// Binary PGM image: header-aware and byte mutations.
    Pgm,
    /// MCAP: record-aware and byte mutations.
    Mcap,
    /// safetensors: mutations of the JSON header (length kept consistent) and of the bytes.
    Safetensors,
    /// Plain bytes.
    Bytes,
}

/// One file of a target's input.
#[derive(Debug, Clone, Copy)]
pub struct PartSpec {
    /// Name the worker writes the part under, in its scratch directory.
    pub file_name: &'static str,
    /// File-name extensions of seed files for this part (lower case, no dot).
    pub extensions: &'static [&'static str],
    pub kind: PartKind,
}

const fn part(
    file_name: &'static str,
    extensions: &'static [&'static str],
    kind: PartKind,
) -> PartSpec {
    PartSpec {
        file_name,
        extensions,
        kind,
    }
}

impl Target {
    /// The name used on the command line and for the corpus directory.
    pub fn name(self) -> &'static str {
        match self {
            Target::World => "world",
            Target::Map => "map",
            Target::Scenario => "scenario",
            Target::Mcap => "mcap",
            Target::Db3 => "db3",
            Target::Rosbag2 => "rosbag2",
            Target::EnmJson => "enm-json",
            Target::Model => "model",
            Target::Tum => "tum",
            Target::Selftest => "selftest",
        }
    }

    /// The files of one input. A multi-part target's seeds are grouped by file stem.
    pub fn parts(self) -> &'static [PartSpec] {
        use PartKind::*;
        const WORLD: &[PartSpec] = &[part("world.toml", &["toml"], Text)];
        const MAP: &[PartSpec] = &[
            part("map.yaml", &["yaml", "yml"], Text),
            part("map.pgm", &["pgm"], Pgm),
        ];
        const SCENARIO: &[PartSpec] = &[part("scenario.toml", &["toml"], Text)];
        const MCAP: &[PartSpec] = &[part("log.mcap", &["mcap"], Mcap)];
        const DB3: &[PartSpec] = &[part("log.db3", &["db3"], Bytes)];
        const ROSBAG2: &[PartSpec] = &[
            part("metadata.yaml", &["yaml", "yml"], Text),
            part("bag_0.mcap", &["mcap"], Mcap),
        ];
        const ENM_JSON: &[PartSpec] = &[part("data.json", &["json"], Text)];
        const MODEL: &[PartSpec] = &[part("model.safetensors", &["safetensors"], Safetensors)];
        const TUM: &[PartSpec] = &[part("traj.tum", &["tum", "txt"], Text)];
        const SELFTEST: &[PartSpec] = &[part("input.bin", &[], Bytes)];
        match self {
            Target::World => WORLD,
            Target::Map => MAP,
            Target::Scenario => SCENARIO,
            Target::Mcap => MCAP,
            Target::Db3 => DB3,
            Target::Rosbag2 => ROSBAG2,
            Target::EnmJson => ENM_JSON,
            Target::Model => MODEL,
            Target::Tum => TUM,
            Target::Selftest => SELFTEST,
        }
    }

    /// Seeds built into the binary (only the self-test has any; the others read a corpus
    /// directory).
    pub fn builtin_seeds(self) -> Option<Vec<Vec<u8>>> {
        (self == Target::Selftest).then(|| {
            vec![
                b"fine: a harmless self-test input".to_vec(),
                b"PANIC on purpose".to_vec(),
            ]
        })
    }

    /// Writes `parts` into `dir` (named by [`Target::parts`]) and runs the reader. `Ok` means
    /// the reader accepted the input, `Err` carries its error message; a crash is a panic
    /// or the death of the process.
    pub fn exec(self, parts: &[Vec<u8>], dir: &Path) -> Result<(), String> {
        for (spec, data) in self.parts().iter().zip(parts) {
            let p = dir.join(spec.file_name);
            std::fs::write(&p, data)
                .map_err(|e| format!("fuzz harness: cannot write {}: {e}", p.display()))?;
        }
        let main = dir.join(self.parts()[0].file_name);
        let main_str = main.to_string_lossy().into_owned();
        let text = |e: &dyn std::fmt::Display| e.to_string();
        match self {
            Target::World | Target::Map => World::load(&main_str).map(drop).map_err(|e| text(&e)),
            Target::Scenario => suite::load(&main_str)
                .map(drop)
                .map_err(|e| format!("{e:#}")),
            Target::Mcap | Target::Db3 => read_bag(&main),
            Target::Rosbag2 => read_bag(dir),
            Target::EnmJson => load_dataset(&main, &DatasetOptions::default())
                .map(drop)
                .map_err(|e| format!("{e:#}")),
            Target::Model => {
                let model = Enm::load(&main).map_err(|e| text(&e))?;
                // what eval-map and localize do next: bounds and queries
                let [x0, y0, x1, y1] = model.bounds();
                let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
                std::hint::black_box(model.sdf(cx, cy));
                std::hint::black_box(model.psdf(cx, cy, 0.7));
                std::hint::black_box(model.sdf(x1 + 10.0, y1 + 10.0));
                std::hint::black_box(model.known_fraction());
                Ok(())
            }
            Target::Tum => logio::tum::load_tum(&main).map(drop).map_err(|e| text(&e)),
            Target::Selftest => self_test(&parts[0]),
        }
    }
}

/// The bag targets: what `localize`, `train` and `export` do with a bag.
fn read_bag(path: &Path) -> Result<(), String> {
    let bag = BagReader::open(path).map_err(|e| e.to_string())?;
    std::hint::black_box(bag.describe_topics());
    std::hint::black_box(bag.message_count());
    let mut decode_errors = Vec::new();
    for raw in bag.messages().map_err(|e| e.to_string())? {
        let raw = raw.map_err(|e| e.to_string())?;
        let ty = raw.type_name();
        let r = if same_type_name(ty, "sensor_msgs/msg/LaserScan") {
            raw.decode::<LaserScan>().map(drop)
        } else if same_type_name(ty, "nav_msgs/msg/Odometry") {
            raw.decode::<Odometry>().map(drop)
        } else if same_type_name(ty, "tf2_msgs/msg/TFMessage") {
            raw.decode::<TFMessage>().map(drop)
        } else if same_type_name(ty, "nav_msgs/msg/OccupancyGrid") {
            raw.decode::<OccupancyGrid>().map(drop)
        } else {
            Ok(())
        };
        if let Err(e) = r {
            decode_errors.push(e.to_string());
        }
    }
    // the typed readers of the training / localization path
    let scans = read_scans(&bag, "/scan").map_err(|e| format!("{e:#}"))?;
    read_pose_track(&bag, "/ground_truth").map_err(|e| format!("{e:#}"))?;
    read_pose_track(&bag, "/odom").map_err(|e| format!("{e:#}"))?;
    let tree = crate::tf::TfTree::read(&bag).map_err(|e| format!("{e:#}"))?;
    laser_mount(&tree, "base_link", &scans[0].header.frame_id);
    match decode_errors.first() {
        Some(e) => Err(e.clone()),
        None => Ok(()),
    }
}

/// Misbehaves on purpose so the tests can check that each kind of crash is caught.
fn self_test(data: &[u8]) -> Result<(), String> {
    if data.starts_with(b"PANIC") {
        panic!("self-test panic on an input starting with PANIC");
    }
    if data.starts_with(b"ABORT") {
        std::process::abort();
    }
    if data.starts_with(b"OOM") {
        // 3 GiB of address space: fails only under the worker's memory cap (the
        // machine itself would grant it), so this checks that the cap is in force
        let v: Vec<u8> = Vec::with_capacity(3 << 30);
        std::hint::black_box(&v);
    }
    if data.starts_with(b"DEEP") {
        fn deep(n: u64, pad: &mut [u8; 256]) -> u64 {
            if n == u64::MAX {
                return 0;
            }
            pad[(n % 256) as usize] = n as u8;
            let mut next = [0u8; 256];
            std::hint::black_box(&mut next);
            deep(n + 1, &mut next) + u64::from(pad[0])
        }
        std::hint::black_box(deep(0, &mut [0u8; 256]));
    }
    if data.starts_with(b"HANG") {
        loop {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
    }
    if data.first() == Some(&b'!') {
        Err("self-test input rejected".into())
    } else {
        Ok(())
    }
}
