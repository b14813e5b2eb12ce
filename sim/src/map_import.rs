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
use crate::limits::MAX_COORDINATE;
use crate::text::compact;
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

/// Most pixels of a map image (decoded before any other allocation sized
/// by the image): 100 million, e.g. 10,000 x 10,000 pixels, a 500 m x 500 m
/// floor at 0.05 m/pixel.
pub const MAX_MAP_PIXELS: u64 = 100_000_000;
/// Most rectangles the occupied pixels of a map may merge into: 2 million
/// (real maps give thousands to a few hundred thousand; more means a noisy
/// or speckled image).
pub const MAX_MAP_RECTS: usize = 2_000_000;

/// Largest `map_server` YAML file, bytes (64 KiB): a real one is a few
/// hundred bytes; the cap is checked before the text is parsed.
pub const MAX_MAP_YAML_BYTES: usize = 64 * 1024;
/// Deepest nesting of flow collections (`[...]`, `{...}`) in a map YAML: a
/// real one nests one level (`origin: [x, y, yaw]`). Checked before parsing,
/// since the YAML parser takes minutes on tens of thousands of levels.
pub const MAX_MAP_YAML_DEPTH: usize = 8;
/// Largest map image file, bytes: 4 bytes per pixel of [`MAX_MAP_PIXELS`]
/// (8-bit RGBA stored uncompressed, 16-bit grey, or ASCII PGM with values up
/// to 255) plus 1 MiB for headers, about 401 MB. Larger files are refused
/// before they are read.
pub const MAX_MAP_IMAGE_BYTES: u64 = 4 * MAX_MAP_PIXELS + (1 << 20);

/// Reads the file at `path` (a map YAML or image) with at most `limit`
/// bytes: a file that is not a regular file (a device such as `/dev/zero`, a
/// FIFO, a directory) or is larger than `limit` is an error message naming
/// the path and the limit, never an unbounded read.
pub fn read_bounded(path: &std::path::Path, limit: u64) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let shown = path.display();
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read `{shown}`: {e}"))?;
    if !meta.is_file() {
        return Err(format!(
            "cannot read `{shown}`: it is not a regular file (a directory, device or pipe); \
             name a map YAML or image file"
        ));
    }
    let too_large = |size: String| {
        format!(
            "cannot read `{shown}`: it is {size} bytes, more than the limit of {limit} bytes for \
             this file (sim::map_import::MAX_MAP_YAML_BYTES / MAX_MAP_IMAGE_BYTES); check the \
             file name, or crop or downscale the map"
        )
    };
    if meta.len() > limit {
        return Err(too_large(meta.len().to_string()));
    }
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read `{shown}`: {e}"))?;
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // One byte past the limit tells a file that grew since the size check.
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read `{shown}`: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(too_large(format!("more than {limit}")));
    }
    Ok(bytes)
}

/// Checks a map YAML text against [`MAX_MAP_YAML_BYTES`] and
/// [`MAX_MAP_YAML_DEPTH`] without parsing it: counts the depth of `[` and
/// `{` outside quoted scalars and comments.
fn check_yaml_size_and_depth(text: &str) -> Result<(), MapImportError> {
    if text.len() > MAX_MAP_YAML_BYTES {
        return Err(plain(format!(
            "the map YAML is {} bytes, more than the limit of {MAX_MAP_YAML_BYTES} bytes \
             (sim::map_import::MAX_MAP_YAML_BYTES); a map_server YAML holds a few keys \
             (image, resolution, origin, ...): check that this is the right file",
            text.len()
        )));
    }
    let mut depth = 0usize;
    let mut line = 1usize;
    // Last non-blank character outside strings on this line, if any, and
    // whether the character just before is a blank (or the line start).
    let mut prev: Option<char> = None;
    let mut after_blank = true;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\n' => {
                line += 1;
                prev = None;
                after_blank = true;
                continue;
            }
            ' ' | '\t' | '\r' => {
                after_blank = true;
                continue;
            }
            '#' if after_blank => {
                // A comment: to the end of the line (the loop counts it).
                while chars.peek().is_some_and(|&n| n != '\n') {
                    chars.next();
                }
                continue;
            }
            // A quoted scalar starts where a scalar may start: at the line
            // start, after `[`, `{` or `,`, or after a blank that follows
            // `:`, `-` or `?`. Elsewhere a quote is part of a plain scalar,
            // so brackets after it are counted.
            '\'' | '"'
                if prev.is_none_or(|p| "[{,".contains(p) || (after_blank && ":-?".contains(p))) =>
            {
                while let Some(n) = chars.next() {
                    match n {
                        '\n' => line += 1,
                        // An escape: skip the escaped character.
                        '\\' if c == '"' => line += usize::from(chars.next() == Some('\n')),
                        // `''` inside single quotes is an escaped quote.
                        '\'' if c == '\'' && chars.peek() == Some(&'\'') => {
                            chars.next();
                        }
                        n if n == c => break,
                        _ => {}
                    }
                }
            }
            '[' | '{' => {
                depth += 1;
                if depth > MAX_MAP_YAML_DEPTH {
                    return Err(plain(format!(
                        "line {line}: brackets nest deeper than {MAX_MAP_YAML_DEPTH} levels \
                         (sim::map_import::MAX_MAP_YAML_DEPTH); a map_server YAML nests one level \
                         (origin: [x, y, yaw]): check that this is the right file"
                    )));
                }
            }
            ']' | '}' => depth = depth.saturating_sub(1),
            _ => {}
        }
        prev = Some(c);
        after_blank = false;
    }
    Ok(())
}

/// Why a map could not be imported: the message, and the YAML key it is
/// about (for the line number), if any.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct MapImportError {
    /// The YAML key the problem is about (`resolution`, `origin`, ...).
    pub key: Option<&'static str>,
    /// What is wrong and what to do.
    pub message: String,
}

fn at(key: &'static str, message: impl Into<String>) -> MapImportError {
    MapImportError {
        key: Some(key),
        message: message.into(),
    }
}

fn plain(message: impl Into<String>) -> MapImportError {
    MapImportError {
        key: None,
        message: message.into(),
    }
}

/// Parse a `map_server` YAML text and its image. `load` returns the bytes of
/// a file named relative to the YAML (the `image` field), or a message.
/// Errors name the key they are about; the caller adds the file name.
///
/// Limits: the YAML has at most [`MAX_MAP_YAML_BYTES`] bytes and
/// [`MAX_MAP_YAML_DEPTH`] levels of brackets (checked before parsing), the
/// image has at most [`MAX_MAP_PIXELS`] pixels, its occupied
/// pixels merge into at most [`MAX_MAP_RECTS`] rectangles, and the map
/// (origin plus image size times resolution, any yaw) stays within
/// [`crate::world::MAX_COORDINATE`] of the origin.
pub fn import_map(
    yaml_text: &str,
    load: &dyn Fn(&str) -> Result<Vec<u8>, String>,
) -> Result<ImportedMap, MapImportError> {
    let MapSettings {
        y,
        origin,
        negate,
        mode,
    } = read_settings(yaml_text)?;
    let rgb = load_image(&y, origin, load)?;
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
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
    let (rects, occupied_cells) =
        merge_occupied(&y.image, res, origin, width, height, occupied_at)?;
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

/// The checked settings of a `map_server` YAML.
struct MapSettings {
    y: MapYaml,
    /// Pose of the lower-left corner: x, y (metres), yaw (radians).
    origin: [f64; 3],
    negate: bool,
    mode: MapMode,
}

/// Parses and checks the YAML (size, depth, keys, value ranges, origin
/// within [`crate::world::MAX_COORDINATE`]).
fn read_settings(yaml_text: &str) -> Result<MapSettings, MapImportError> {
    check_yaml_size_and_depth(yaml_text)?;
    let y: MapYaml = serde_yaml_ng::from_str(yaml_text).map_err(|e| {
        plain(format!(
            "{e} (expected keys: image, resolution, origin, occupied_thresh, free_thresh, negate, mode)"
        ))
    })?;
    if !(y.resolution > 0.0 && y.resolution.is_finite()) {
        return Err(at(
            "resolution",
            format!(
                "resolution must be > 0 m/pixel, got {}",
                compact(y.resolution)
            ),
        ));
    }
    let origin = match y.origin.as_slice() {
        [x, yy] => [*x, *yy, 0.0],
        [x, yy, yaw] => [*x, *yy, *yaw],
        _ => {
            return Err(at(
                "origin",
                format!("origin must be [x, y, yaw], got {} values", y.origin.len()),
            ));
        }
    };
    if origin.iter().any(|v| !v.is_finite()) {
        return Err(at("origin", "origin values must be finite"));
    }
    if origin[0].abs() > MAX_COORDINATE || origin[1].abs() > MAX_COORDINATE {
        return Err(at(
            "origin",
            format!(
                "origin [{}, {}] lies beyond the world limit of {} m from the map frame's origin \
                 (sim::world::MAX_COORDINATE)",
                compact(origin[0]),
                compact(origin[1]),
                compact(MAX_COORDINATE)
            ),
        ));
    }
    for (name, v) in [
        ("occupied_thresh", y.occupied_thresh),
        ("free_thresh", y.free_thresh),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return Err(at(name, format!("{name} must be in [0, 1], got {v}")));
        }
    }
    if y.free_thresh > y.occupied_thresh {
        return Err(at(
            "free_thresh",
            format!(
                "free_thresh ({}) must not exceed occupied_thresh ({})",
                y.free_thresh, y.occupied_thresh
            ),
        ));
    }
    let negate = match y.negate {
        Negate::Unset => false,
        Negate::Int(0) | Negate::Bool(false) => false,
        Negate::Int(1) | Negate::Bool(true) => true,
        Negate::Int(v) => return Err(at("negate", format!("negate must be 0 or 1, got {v}"))),
    };
    let mode = match y.mode.as_deref().unwrap_or("trinary") {
        "trinary" => MapMode::Trinary,
        "scale" => MapMode::Scale,
        "raw" => MapMode::Raw,
        other => {
            return Err(at(
                "mode",
                format!("mode must be trinary, scale or raw, got `{other}`"),
            ));
        }
    };
    Ok(MapSettings {
        y,
        origin,
        negate,
        mode,
    })
}

/// Loads and decodes the map image, after checking its size against
/// [`MAX_MAP_PIXELS`] and its extent against [`crate::world::MAX_COORDINATE`]
/// (before anything is allocated for the pixels).
fn load_image(
    y: &MapYaml,
    origin: [f64; 3],
    load: &dyn Fn(&str) -> Result<Vec<u8>, String>,
) -> Result<image::RgbImage, MapImportError> {
    let bytes = load(&y.image).map_err(|m| at("image", m))?;
    let undecodable = |e: image::ImageError| {
        at(
            "image",
            format!(
                "cannot decode map image `{}`: {e} (use PGM or PNG)",
                y.image
            ),
        )
    };
    // The size first, so that nothing is allocated for an absurd image.
    let (w, h) = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| undecodable(image::ImageError::IoError(e)))?
        .into_dimensions()
        .map_err(undecodable)?;
    if w as u64 * h as u64 > MAX_MAP_PIXELS {
        return Err(at(
            "image",
            format!(
                "map image `{}` has {w} x {h} pixels, more than the limit of {} \
                 (sim::map_import::MAX_MAP_PIXELS, e.g. 500 m x 500 m at 0.05 m/pixel); crop or \
                 downsample the map",
                y.image,
                compact(MAX_MAP_PIXELS as f64)
            ),
        ));
    }
    let extent = (w as f64).hypot(h as f64) * y.resolution;
    if origin[0].abs() + extent > MAX_COORDINATE || origin[1].abs() + extent > MAX_COORDINATE {
        return Err(at(
            "resolution",
            format!(
                "the map is {} x {} m ({w} x {h} pixels at {} m/pixel) and reaches beyond the \
                 world limit of {} m from the origin (sim::world::MAX_COORDINATE); resolution is \
                 metres per pixel (typically 0.05): check it",
                compact(w as f64 * y.resolution),
                compact(h as f64 * y.resolution),
                compact(y.resolution),
                compact(MAX_COORDINATE)
            ),
        ));
    }
    let img = image::load_from_memory(&bytes).map_err(undecodable)?;
    let rgb = img.to_rgb8();
    if rgb.width() == 0 || rgb.height() == 0 {
        return Err(at("image", format!("map image `{}` is empty", y.image)));
    }
    Ok(rgb)
}

/// Merges the occupied pixels of a `width` x `height` image (`occupied_at(col,
/// row)`, row 0 at the top) into map-frame rectangles: runs along each row,
/// then identical runs of consecutive rows. Returns the rectangles and the
/// number of occupied pixels; more than [`MAX_MAP_RECTS`] rectangles is an
/// error naming `image_name`.
fn merge_occupied(
    image_name: &str,
    res: f64,
    origin: [f64; 3],
    width: usize,
    height: usize,
    occupied_at: impl Fn(usize, usize) -> bool,
) -> Result<(Vec<Shape>, usize), MapImportError> {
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
        if rects.len() + next.len() > MAX_MAP_RECTS {
            return Err(at(
                "image",
                format!(
                    "the occupied pixels of map image `{}` merge into more than {} rectangles \
                     (sim::map_import::MAX_MAP_RECTS) by row {row} of {height}: the image is too \
                     speckled; clean it (remove isolated pixels) or crop it",
                    image_name,
                    compact(MAX_MAP_RECTS as f64)
                ),
            ));
        }
        active = next;
    }
    Ok((rects, occupied_cells))
}
