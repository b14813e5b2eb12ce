//! TUM trajectory files: one pose per line, `t x y z qx qy qz qw`, the format `evo` reads.
//!
//! `t` is written as seconds with exactly nine decimals (nanosecond precision, no rounding);
//! positions are metres; the quaternion is the orientation of the body in the trajectory's
//! frame (e.g. `base_link` in `map`). Lines starting with `#` and blank lines are ignored on
//! read.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use crate::error::LogError;
use crate::planar::{quaternion_to_yaw, yaw_to_quaternion};

/// One stamped pose of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumPose {
    /// Time stamp, nanoseconds.
    pub stamp_ns: u64,
    /// Position (x, y, z) in metres.
    pub position: [f64; 3],
    /// Orientation quaternion (qx, qy, qz, qw).
    pub orientation: [f64; 4],
}

impl TumPose {
    /// A planar pose: (x, y) metres, z = 0, rotation `yaw` radians about +z.
    pub fn planar(stamp_ns: u64, x: f64, y: f64, yaw: f64) -> Self {
        let q = yaw_to_quaternion(yaw);
        Self {
            stamp_ns,
            position: [x, y, 0.0],
            orientation: [q.x, q.y, q.z, q.w],
        }
    }

    /// (x, y, yaw) in metres and radians.
    pub fn to_planar(&self) -> (f64, f64, f64) {
        let [qx, qy, qz, qw] = self.orientation;
        let yaw = quaternion_to_yaw(&crate::msg::Quaternion {
            x: qx,
            y: qy,
            z: qz,
            w: qw,
        });
        (self.position[0], self.position[1], yaw)
    }

    /// Time stamp in seconds.
    pub fn time_s(&self) -> f64 {
        self.stamp_ns as f64 * 1e-9
    }
}

/// Formats nanoseconds as seconds with nine decimals, e.g. `12.000000345`.
pub fn format_stamp(stamp_ns: u64) -> String {
    format!(
        "{}.{:09}",
        stamp_ns / 1_000_000_000,
        stamp_ns % 1_000_000_000
    )
}

/// Parses a time stamp in seconds to nanoseconds, exactly (decimal arithmetic, no floats):
/// plain decimals (`12.000000345`) and exponent notation (`1.403636580013555e+09`, as numpy
/// writes) both work; digits past the ninth decimal are truncated. Negative or malformed
/// stamps give `None`.
pub fn parse_stamp(s: &str) -> Option<u64> {
    let s = s.strip_prefix('+').unwrap_or(s);
    let (mantissa, exp) = match s.split_once(['e', 'E']) {
        Some((m, e)) => (
            m,
            e.strip_prefix('+')
                .unwrap_or(e)
                .parse::<i32>()
                .ok()?
                .clamp(-100, 100),
        ),
        None => (s, 0),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return None;
    }
    // all digits, with the decimal point moved by the exponent
    let digits: Vec<u8> = int.bytes().chain(frac.bytes()).map(|b| b - b'0').collect();
    let point = int.len() as i64 + i64::from(exp);
    if point > 20 {
        // more than 20 integer digits overflow u64 nanoseconds unless the value is zero
        return digits.iter().all(|&d| d == 0).then_some(0);
    }
    let digit = |i: i64| -> u64 {
        if i < 0 || i >= digits.len() as i64 {
            0
        } else {
            u64::from(digits[i as usize])
        }
    };
    let mut secs: u64 = 0;
    for i in 0..point.max(0) {
        secs = secs.checked_mul(10)?.checked_add(digit(i))?;
    }
    let mut ns: u64 = 0;
    for k in 0..9 {
        ns = ns * 10 + digit(point + k);
    }
    secs.checked_mul(1_000_000_000)?.checked_add(ns)
}

/// Writes poses as TUM lines. Non-finite values are rejected ([`LogError::Invalid`]).
pub fn write_tum<W: Write>(mut w: W, poses: &[TumPose]) -> Result<(), LogError> {
    let io = |source| LogError::Io {
        path: PathBuf::from("<output>"),
        source,
    };
    for p in poses {
        let vals = p.position.iter().chain(p.orientation.iter());
        if vals.clone().any(|v| !v.is_finite()) {
            return Err(LogError::Invalid(format!(
                "TUM pose at t = {} s has a non-finite value: {p:?}",
                format_stamp(p.stamp_ns)
            )));
        }
        let [x, y, z] = p.position;
        let [qx, qy, qz, qw] = p.orientation;
        writeln!(
            w,
            "{} {x} {y} {z} {qx} {qy} {qz} {qw}",
            format_stamp(p.stamp_ns)
        )
        .map_err(io)?;
    }
    Ok(())
}

/// Writes a TUM file (atomically: the file appears complete or not at all).
pub fn save_tum(path: impl AsRef<Path>, poses: &[TumPose]) -> Result<(), LogError> {
    let path = path.as_ref();
    crate::fsutil::write_atomically(path, |w| {
        write_tum(w, poses).map_err(|e| match e {
            LogError::Io { source, .. } => LogError::Io {
                path: path.to_path_buf(),
                source,
            },
            other => other,
        })
    })
}

fn read_tum_named<R: BufRead>(r: R, name: &Path) -> Result<Vec<TumPose>, LogError> {
    let mut out = Vec::new();
    for (i, line) in r.lines().enumerate() {
        let line = line.map_err(|source| LogError::Io {
            path: name.to_path_buf(),
            source,
        })?;
        let err = |msg: String| LogError::Parse {
            path: name.to_path_buf(),
            line: i + 1,
            msg,
        };
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = t.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(err(format!(
                "expected 8 values `t x y z qx qy qz qw`, found {}",
                fields.len()
            )));
        }
        let stamp_ns =
            parse_stamp(fields[0]).ok_or_else(|| err(format!("bad time stamp `{}`", fields[0])))?;
        let mut v = [0.0f64; 7];
        for (k, f) in fields[1..].iter().enumerate() {
            v[k] = f
                .parse::<f64>()
                .map_err(|_| err(format!("bad number `{f}`")))?;
        }
        out.push(TumPose {
            stamp_ns,
            position: [v[0], v[1], v[2]],
            orientation: [v[3], v[4], v[5], v[6]],
        });
    }
    Ok(out)
}

/// Reads TUM lines (errors name the line).
pub fn read_tum<R: BufRead>(r: R) -> Result<Vec<TumPose>, LogError> {
    read_tum_named(r, Path::new("<input>"))
}

/// Reads a TUM file.
pub fn load_tum(path: impl AsRef<Path>) -> Result<Vec<TumPose>, LogError> {
    let path = path.as_ref();
    let f = std::fs::File::open(path).map_err(|source| LogError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    read_tum_named(std::io::BufReader::new(f), path)
}
