//! The process's resident memory (`/proc/self/status`) and the soak's memory check.

use crate::scenario::record::Check;

const MIB: f64 = 1024.0 * 1024.0;

/// Resident memory of this process, from `/proc/self/status` (Linux);
/// `None` where it is unavailable.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Memory {
    /// VmRSS: resident set now, bytes.
    pub rss: Option<u64>,
    /// VmHWM: peak resident set so far, bytes.
    pub peak: Option<u64>,
}

impl Memory {
    /// Reads `/proc/self/status`; both fields are `None` when it cannot be
    /// read (not Linux).
    pub fn now() -> Self {
        std::fs::read_to_string("/proc/self/status")
            .map(|t| Self::parse(&t))
            .unwrap_or_default()
    }

    /// The VmRSS and VmHWM lines of a `/proc/<pid>/status` text (`kB` there
    /// means KiB).
    pub fn parse(status: &str) -> Self {
        let field = |key: &str| {
            status.lines().find_map(|l| {
                let rest = l.strip_prefix(key)?.strip_prefix(':')?;
                let kib: u64 = rest.trim().strip_suffix("kB")?.trim().parse().ok()?;
                Some(kib * 1024)
            })
        };
        Self {
            rss: field("VmRSS"),
            peak: field("VmHWM"),
        }
    }

    /// VmRSS, MiB.
    pub fn rss_mib(&self) -> Option<f64> {
        self.rss.map(|b| b as f64 / MIB)
    }

    /// VmHWM, MiB.
    pub fn peak_mib(&self) -> Option<f64> {
        self.peak.map(|b| b as f64 / MIB)
    }
}

/// Resets this process's peak RSS to its current RSS (Linux 4.0+: `5` to
/// `/proc/self/clear_refs`), so that the peak reflects the soak loop and not
/// the model loading (or training) before it. False where not supported.
pub(super) fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The memory check: the peak at the end may exceed the peak after the
/// warm-up by `tolerance_mib`. None when it cannot be made.
pub fn memory_check(
    after_warmup_mib: Option<f64>,
    end_mib: Option<f64>,
    tolerance_mib: f64,
) -> Option<Check> {
    let growth = end_mib? - after_warmup_mib?;
    Some(Check {
        name: "peak_rss_growth_mib".into(),
        limit: tolerance_mib,
        value: Some(growth),
        passed: growth <= tolerance_mib,
    })
}
