//! Import of ROS `map_server` maps (YAML + PGM/PNG image) as static geometry.
//!
//! Conventions follow `map_server`: the image's row 0 is the top of the map
//! (largest y), `origin = [x, y, yaw]` is the `map`-frame pose (metres,
//! radians) of the lower-left corner of the lower-left pixel, and the map
//! is rotated by `yaw` about that corner. For a pixel value `v` (mean of the
//! colour channels, 0..255) the occupancy probability is
//! `p = (255 - v) / 255`, or `p = v / 255` with `negate: 1`.
//! - `mode: trinary` (default) and `mode: scale`: a pixel is occupied when
//!   `p > occupied_thresh`;
//! - `mode: raw`: the value is an occupancy percentage; occupied when
//!   `occupied_thresh * 100 < v <= 100`.
//!
//! Unknown and free pixels both become free space (no solid). Occupied pixels
//! are merged into rectangles: first runs along each image row, then
//! identical runs in consecutive rows, which keeps the shape count small.

use crate::geometry::Shape;
use rapier2d::glamx::DVec2;
use serde::Deserialize;
use std::collections::BTreeMap;

/// `map_server` YAML fields.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: Vec<f64>,
    #[serde(default = "default_occupied")]
    occupied_thresh: f64,
    #[serde(default = "default_free")]
    free_thresh: f64,
    #[serde(default)]
    negate: Negate,
    #[serde(default)]
    mode: Option<String>,
}

#[derive(Clone, Copy, Debug, Deserialize, Default)]
#[serde(untagged)]
enum Negate {
    #[default]
    #[serde(skip)]
    Unset,
    Int(i64),
    Bool(bool),
}

fn default_occupied() -> f64 {
    0.65
}

fn default_free() -> f64 {
    0.196
}

/// How pixel values are turned into occupancy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapMode {
    Trinary,
    Scale,
    Raw,
}

/// A decoded map: its parameters and the occupied rectangles (`map` frame).
#[derive(Clone, Debug)]
pub struct ImportedMap {
    /// Cell size, metres.
    pub resolution: f64,
    /// Pose of the lower-left corner (x, y metres; yaw radians).
    pub origin: [f64; 3],
    /// Image size in pixels.
    pub width: usize,
    pub height: usize,
    pub negate: bool,
    pub mode: MapMode,
    /// Occupied pixels merged into rectangles.
    pub rects: Vec<Shape>,
    /// Number of occupied pixels.
    pub occupied_cells: usize,
}

/// Parse a `map_server` YAML text and its image. `load` returns the bytes of
/// a file named relative to the YAML (the `image` field), or a message.
/// Errors are plain messages; the caller adds the file name.
pub fn import_map(
    yaml_text: &str,
    load: &dyn Fn(&str) -> Result<Vec<u8>, String>,
) -> Result<ImportedMap, String> {
    let y: MapYaml = serde_yaml_ng::from_str(yaml_text).map_err(|e| {
        format!(
            "{e} (expected keys: image, resolution, origin, occupied_thresh, free_thresh, negate, mode)"
        )
    })?;
    if !(y.resolution > 0.0 && y.resolution.is_finite()) {
        return Err(format!(
            "resolution must be > 0 m/pixel, got {}",
            y.resolution
        ));
    }
    let origin = match y.origin.as_slice() {
        [x, yy] => [*x, *yy, 0.0],
        [x, yy, yaw] => [*x, *yy, *yaw],
        _ => {
            return Err(format!(
                "origin must be [x, y, yaw], got {} values",
                y.origin.len()
            ));
        }
    };
    if origin.iter().any(|v| !v.is_finite()) {
        return Err("origin values must be finite".into());
    }
    for (name, v) in [
        ("occupied_thresh", y.occupied_thresh),
        ("free_thresh", y.free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(format!("{name} must be in [0, 1], got {v}"));
        }
    }
    if y.free_thresh > y.occupied_thresh {
        return Err(format!(
            "free_thresh ({}) must not exceed occupied_thresh ({})",
            y.free_thresh, y.occupied_thresh
        ));
    }
    let negate = match y.negate {
        Negate::Unset => false,
        Negate::Int(0) | Negate::Bool(false) => false,
        Negate::Int(1) | Negate::Bool(true) => true,
        Negate::Int(v) => return Err(format!("negate must be 0 or 1, got {v}")),
    };
    let mode = match y.mode.as_deref().unwrap_or("trinary") {
        "trinary" => MapMode::Trinary,
        "scale" => MapMode::Scale,
        "raw" => MapMode::Raw,
        other => return Err(format!("mode must be trinary, scale or raw, got `{other}`")),
    };
    let bytes = load(&y.image)?;
    let img = image::load_from_memory(&bytes).map_err(|e| {
        format!(
            "cannot decode map image `{}`: {e} (use PGM or PNG)",
            y.image
        )
    })?;
    let rgb = img.to_rgb8();
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    if width == 0 || height == 0 {
        return Err(format!("map image `{}` is empty", y.image));
    }
    let occupied_at = |col: usize, row: usize| -> bool {
        let px = rgb.get_pixel(col as u32, row as u32).0;
        let v = (px[0] as f64 + px[1] as f64 + px[2] as f64) / 3.0;
        match mode {
            MapMode::Raw => v > y.occupied_thresh * 100.0 && v <= 100.0,
            MapMode::Trinary | MapMode::Scale => {
                let p = if negate {
                    v / 255.0
                } else {
                    (255.0 - v) / 255.0
                };
                p > y.occupied_thresh
            }
        }
    };

    let res = y.resolution;
    let (s, c) = (libm::sin(origin[2]), libm::cos(origin[2]));
    let o = DVec2::new(origin[0], origin[1]);
    let to_map = |col: usize, row_from_bottom: usize| -> DVec2 {
        let l = DVec2::new(col as f64 * res, row_from_bottom as f64 * res);
        o + DVec2::new(c * l.x - s * l.y, s * l.x + c * l.y)
    };
    let mut rects = Vec::new();
    let mut occupied_cells = 0usize;
    // Active vertical merges: (first col, end col) -> first image row.
    let mut active: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    let emit = |c0: usize, c1: usize, r0: usize, r1: usize, rects: &mut Vec<Shape>| {
        // Image rows r0..r1 (top = 0) span rows-from-bottom height-r1 .. height-r0.
        let (b0, b1) = (height - r1, height - r0);
        rects.push(Shape::Polygon(vec![
            to_map(c0, b0),
            to_map(c1, b0),
            to_map(c1, b1),
            to_map(c0, b1),
        ]));
    };
    for row in 0..=height {
        let mut runs = Vec::new();
        if row < height {
            let mut col = 0;
            while col < width {
                if occupied_at(col, row) {
                    let start = col;
                    while col < width && occupied_at(col, row) {
                        col += 1;
                    }
                    occupied_cells += col - start;
                    runs.push((start, col));
                } else {
                    col += 1;
                }
            }
        }
        let mut next = BTreeMap::new();
        for run in runs {
            let first_row = active.remove(&run).unwrap_or(row);
            next.insert(run, first_row);
        }
        for (&(c0, c1), &r0) in &active {
            emit(c0, c1, r0, row, &mut rects);
        }
        active = next;
    }
    Ok(ImportedMap {
        resolution: res,
        origin,
        width,
        height,
        negate,
        mode,
        rects,
        occupied_cells,
    })
}
