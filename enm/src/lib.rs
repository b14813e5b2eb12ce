//! Efficient neural map (ENM): a dense feature grid plus two tiny MLPs that
//! predict a signed distance (SDF) and a direction-aware projective signed
//! distance (PSDF) in the `map` frame. Units: metres and radians.
//!
//! API STUB: these public signatures are shared with the `mcl` crate. The
//! bodies are filled in by the ENM work.

/// Value predicted for both SDF and PSDF in unknown space (cells never touched
/// by training, or outside the grid), metres.
pub const UNKNOWN_DISTANCE: f32 = 5.0;

/// A trained (or loaded) ENM.
#[derive(Clone, Debug)]
pub struct Enm {}

impl Enm {
    /// Signed distance (metres) at map-frame point (x, y).
    pub fn sdf(&self, _x: f32, _y: f32) -> f32 {
        unimplemented!("enm stub")
    }

    /// Projective signed distance (metres) at (x, y) along the map-frame ray
    /// direction `angle` (radians).
    pub fn psdf(&self, _x: f32, _y: f32, _angle: f32) -> f32 {
        unimplemented!("enm stub")
    }

    /// Batched query, structure of arrays. All slices have the same length.
    /// `angles` are map-frame ray directions in radians.
    pub fn query_batch(
        &self,
        _xs: &[f32],
        _ys: &[f32],
        _angles: &[f32],
        _sdf: &mut [f32],
        _psdf: &mut [f32],
    ) {
        unimplemented!("enm stub")
    }

    /// Batched SDF-only query (used e.g. to sample free space).
    pub fn sdf_batch(&self, _xs: &[f32], _ys: &[f32], _sdf: &mut [f32]) {
        unimplemented!("enm stub")
    }

    /// Map-frame bounds of the feature grid: (min_x, min_y, max_x, max_y), metres.
    pub fn bounds(&self) -> [f32; 4] {
        unimplemented!("enm stub")
    }
}
