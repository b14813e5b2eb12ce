//! The location error of a soak, streamed: the stretches above a bound and
//! the error statistics of a window of frames.

/// Streams the location error and finds the longest stretch above a bound.
#[derive(Clone, Debug)]
pub struct Excursions {
    bound_m: f64,
    limit_s: f64,
    since: Option<f64>,
    /// Longest stretch with every frame above the bound, seconds (from its
    /// first frame to its last).
    pub longest_s: f64,
    /// Start of the first stretch longer than the limit, seconds.
    pub lost_at: Option<f64>,
}

impl Excursions {
    /// Lost track when the error stays above `bound_m` metres for longer than
    /// `limit_s` seconds.
    pub fn new(bound_m: f64, limit_s: f64) -> Self {
        Self {
            bound_m,
            limit_s,
            since: None,
            longest_s: 0.0,
            lost_at: None,
        }
    }

    /// One frame at `t` seconds with location error `err_m` metres. Returns
    /// true once track is lost (at this frame or before).
    pub fn add(&mut self, t: f64, err_m: f64) -> bool {
        // NaN counts as off track.
        if err_m > self.bound_m || err_m.is_nan() {
            let s = *self.since.get_or_insert(t);
            self.longest_s = self.longest_s.max(t - s);
            if t - s > self.limit_s && self.lost_at.is_none() {
                self.lost_at = Some(s);
            }
        } else {
            self.since = None;
        }
        self.lost_at.is_some()
    }
}

/// Error statistics over a stretch of frames (streamed).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Window {
    pub(super) frames: u64,
    pub(super) sum_sq_m: f64,
    pub(super) sum_sq_rad: f64,
    pub(super) max_m: f64,
    pub(super) max_rad: f64,
    pub(super) lost_updates: u64,
    pub(super) reexpansions: u64,
}

impl Window {
    pub(super) fn add(&mut self, err_m: f64, err_rad: f64) {
        self.frames += 1;
        self.sum_sq_m += err_m * err_m;
        self.sum_sq_rad += err_rad * err_rad;
        self.max_m = self.max_m.max(err_m);
        self.max_rad = self.max_rad.max(err_rad);
    }

    /// Location RMSE, cm.
    pub(super) fn rmse_cm(&self) -> Option<f64> {
        (self.frames > 0).then(|| 100.0 * (self.sum_sq_m / self.frames as f64).sqrt())
    }

    /// Yaw RMSE, degrees.
    pub(super) fn rmse_deg(&self) -> Option<f64> {
        (self.frames > 0).then(|| (self.sum_sq_rad / self.frames as f64).sqrt().to_degrees())
    }
}
