//! Occupancy grids (ROS `nav_msgs/OccupancyGrid` layout) and their exact
//! Euclidean distance transform.

use crate::error::MclError;

/// Floor of an f64 as i64, without the slow software `floor` of the
/// baseline x86-64 target: `libm::floor(v) as i64` for every `v`
/// (saturating beyond the i64 range, 0 for NaN).
#[inline]
pub(crate) fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Cell values at or above this count as occupied (map_server's
/// `occupied_thresh` 0.65 on the 0..100 scale).
pub const OCCUPIED_THRESHOLD: i8 = 65;
/// Cell values in 0..=this count as free (map_server's `free_thresh` 0.25).
pub const FREE_THRESHOLD: i8 = 25;

/// An occupancy grid in the `map` frame. Cell (i, j) (column i, row j) covers
/// `[origin_x + i*resolution, origin_x + (i+1)*resolution)` in x and likewise
/// in y; `cells[j * width + i]` is 0 (free) .. 100 (occupied) or -1 (unknown).
/// The grid is axis-aligned (no origin yaw).
#[derive(Clone, Debug, PartialEq)]
pub struct GridMap {
    /// Cell edge length, metres.
    pub resolution: f64,
    /// Map-frame x of the lower-left corner of cell (0, 0), metres.
    pub origin_x: f64,
    /// Map-frame y of the lower-left corner of cell (0, 0), metres.
    pub origin_y: f64,
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// Row-major cell values.
    pub cells: Vec<i8>,
}

impl GridMap {
    /// Builds a grid, checking the sizes.
    pub fn new(
        resolution: f64,
        origin_x: f64,
        origin_y: f64,
        width: usize,
        height: usize,
        cells: Vec<i8>,
    ) -> Result<Self, MclError> {
        let g = Self {
            resolution,
            origin_x,
            origin_y,
            width,
            height,
            cells,
        };
        g.validate()?;
        Ok(g)
    }

    /// Checks that the grid is usable.
    pub fn validate(&self) -> Result<(), MclError> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(MclError::InvalidGrid(format!(
                "resolution {} must be a positive number of metres per cell",
                self.resolution
            )));
        }
        if !(self.origin_x.is_finite() && self.origin_y.is_finite()) {
            return Err(MclError::InvalidGrid("origin is NaN or infinite".into()));
        }
        if self.width == 0 || self.height == 0 {
            return Err(MclError::InvalidGrid(format!(
                "grid is {} x {} cells; it needs at least one cell",
                self.width, self.height
            )));
        }
        if self.cells.len() != self.width * self.height {
            return Err(MclError::InvalidGrid(format!(
                "{} cells given for a {} x {} grid (expected {})",
                self.cells.len(),
                self.width,
                self.height,
                self.width * self.height
            )));
        }
        Ok(())
    }

    /// Cell (column, row) containing map-frame point (x, y), if inside.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let fx = (x - self.origin_x) / self.resolution;
        let fy = (y - self.origin_y) / self.resolution;
        // Truncation is the floor for non-negative values.
        if fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64 {
            Some((fx as usize, fy as usize))
        } else {
            None
        }
    }

    /// Map-frame centre of cell (i, j), metres.
    pub fn cell_center(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.origin_x + (i as f64 + 0.5) * self.resolution,
            self.origin_y + (j as f64 + 0.5) * self.resolution,
        )
    }

    /// Value of cell (i, j).
    pub fn value(&self, i: usize, j: usize) -> i8 {
        self.cells[j * self.width + i]
    }

    /// True if the cell value counts as occupied.
    pub fn is_occupied_value(v: i8) -> bool {
        v >= OCCUPIED_THRESHOLD
    }

    /// True if the cell value counts as free (unknown -1 is not free).
    pub fn is_free_value(v: i8) -> bool {
        (0..=FREE_THRESHOLD).contains(&v)
    }

    /// Map-frame bounds [min_x, min_y, max_x, max_y], metres.
    pub fn bounds(&self) -> [f64; 4] {
        [
            self.origin_x,
            self.origin_y,
            self.origin_x + self.width as f64 * self.resolution,
            self.origin_y + self.height as f64 * self.resolution,
        ]
    }
}

/// Distance from every cell centre to the nearest occupied cell centre,
/// metres, capped at `max_dist`. Computed exactly (Felzenszwalb-Huttenlocher
/// squared Euclidean distance transform, one pass per axis).
#[derive(Clone, Debug, PartialEq)]
pub struct DistanceField {
    /// Grid geometry (same as the source grid).
    pub resolution: f64,
    /// Map-frame x of the lower-left corner, metres.
    pub origin_x: f64,
    /// Map-frame y of the lower-left corner, metres.
    pub origin_y: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Cap, metres; also the value off the map and with no occupied cell.
    pub max_dist: f64,
    /// Row-major distances, metres.
    pub dist: Vec<f32>,
}

impl DistanceField {
    /// Distance transform of `grid` capped at `max_dist` metres.
    pub fn new(grid: &GridMap, max_dist: f64) -> Result<Self, MclError> {
        grid.validate()?;
        if !(max_dist.is_finite() && max_dist > 0.0) {
            return Err(MclError::InvalidConfig(format!(
                "likelihood max distance {max_dist} must be a positive number of metres"
            )));
        }
        let (w, h) = (grid.width, grid.height);
        let d2 = squared_edt(w, h, |i| GridMap::is_occupied_value(grid.cells[i]));
        let dist = d2
            .iter()
            .map(|&v| (libm::sqrt(v) * grid.resolution).min(max_dist) as f32)
            .collect();
        Ok(Self {
            resolution: grid.resolution,
            origin_x: grid.origin_x,
            origin_y: grid.origin_y,
            width: w,
            height: h,
            max_dist,
            dist,
        })
    }

    /// Distance (metres) at the cell containing map-frame (x, y); `max_dist`
    /// off the map.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let fx = (x - self.origin_x) / self.resolution;
        let fy = (y - self.origin_y) / self.resolution;
        if fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64 {
            self.dist[fy as usize * self.width + fx as usize] as f64
        } else {
            self.max_dist
        }
    }

    /// Distance (metres) of cell (i, j).
    pub fn cell(&self, i: usize, j: usize) -> f64 {
        self.dist[j * self.width + i] as f64
    }
}

/// Value standing for "no site": larger than any squared distance on a grid.
const FAR: f64 = 1.0e20;

/// Squared Euclidean distance (in cells^2) from each cell to the nearest
/// site; `FAR`-sized where there is no site at all.
pub(crate) fn squared_edt(w: usize, h: usize, site: impl Fn(usize) -> bool) -> Vec<f64> {
    let mut g: Vec<f64> = (0..w * h)
        .map(|i| if site(i) { 0.0 } else { FAR })
        .collect();
    let n = w.max(h);
    let mut f = vec![0.0; n];
    let mut d = vec![0.0; n];
    let mut v = vec![0usize; n];
    let mut z = vec![0.0; n + 1];
    // Columns (along y).
    for i in 0..w {
        for j in 0..h {
            f[j] = g[j * w + i];
        }
        lower_envelope(&f[..h], &mut d[..h], &mut v, &mut z);
        for j in 0..h {
            g[j * w + i] = d[j];
        }
    }
    // Rows (along x).
    for j in 0..h {
        f[..w].copy_from_slice(&g[j * w..(j + 1) * w]);
        lower_envelope(&f[..w], &mut d[..w], &mut v, &mut z);
        g[j * w..(j + 1) * w].copy_from_slice(&d[..w]);
    }
    g
}

/// 1D squared distance transform: d[q] = min_p (q - p)^2 + f[p], via the
/// lower envelope of the parabolas rooted at each p.
fn lower_envelope(f: &[f64], d: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        let qf = q as f64;
        loop {
            let p = v[k] as f64;
            let s = ((f[q] + qf * qf) - (f[v[k]] + p * p)) / (2.0 * qf - 2.0 * p);
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0: the new parabola dominates from -inf.
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f64::INFINITY;
            }
            break;
        }
    }
    let mut k = 0usize;
    for (q, dq) in d.iter_mut().enumerate() {
        let qf = q as f64;
        while z[k + 1] < qf {
            k += 1;
        }
        let p = v[k] as f64;
        *dq = (qf - p) * (qf - p) + f[v[k]];
    }
}

#[cfg(test)]
mod tests {
    use super::floor_i64;

    #[test]
    fn floor_i64_is_libm_floor_cast_for_every_input() {
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            1e300,
            -1e300,
            i64::MAX as f64,
            i64::MIN as f64,
            -1e19,
            1e19,
        ];
        for k in -40..=40 {
            let c = k as f64 * 0.25;
            values.push(c);
            values.push(f64::from_bits(c.to_bits() + 1));
            values.push(f64::from_bits(c.to_bits().wrapping_sub(1)));
        }
        for v in values {
            assert_eq!(floor_i64(v), libm::floor(v) as i64, "{v:e}");
        }
    }
}
