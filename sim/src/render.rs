//! Top-down PNG rendering of a world (`map` frame, y up).

use crate::geometry::{PosePosition, SolidKind};
use crate::text::compact;
use crate::world::{World, WorldError};
use image::{ImageFormat, Rgb, RgbImage};
use rapier2d::glamx::DVec2;
use std::path::Path;

/// Largest image [`World::render_png`] writes, pixels: 64 million, e.g.
/// 8000 x 8000 (a 200 m x 200 m floor at 40 pixels per metre).
pub const MAX_RENDER_PIXELS: f64 = 64.0e6;

/// Border around the drawn content, metres.
const MARGIN: f64 = 0.5;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const WALL: Rgb<u8> = Rgb([0, 0, 0]);
const FURNITURE: Rgb<u8> = Rgb([140, 140, 140]);
const MAP_CELL: Rgb<u8> = Rgb([40, 40, 40]);
const PERSON: Rgb<u8> = Rgb([240, 130, 0]);
const MAPPING: Rgb<u8> = Rgb([30, 90, 230]);
const START: Rgb<u8> = Rgb([0, 170, 60]);
const ROUTE_COLOURS: [Rgb<u8>; 5] = [
    Rgb([200, 30, 160]),
    Rgb([0, 160, 170]),
    Rgb([150, 100, 20]),
    Rgb([120, 40, 200]),
    Rgb([220, 40, 40]),
];

impl World {
    /// Render a top-down PNG (map-frame y up) at `pixels_per_metre`: walls
    /// black, furniture grey, imported map cells dark grey, people's paths
    /// orange, routes in distinct colours, the mapping route blue and the
    /// start pose green.
    pub fn render_png(&self, path: &Path, pixels_per_metre: f64) -> Result<(), WorldError> {
        render_world(self, path, pixels_per_metre)
    }
}

struct Canvas {
    img: RgbImage,
    min: DVec2,
    max_y: f64,
    ppm: f64,
}

impl Canvas {
    /// Pixel coordinates (fractional) of a map point.
    fn px(&self, p: DVec2) -> DVec2 {
        DVec2::new((p.x - self.min.x) * self.ppm, (self.max_y - p.y) * self.ppm)
    }

    /// Map point at the centre of pixel (i, j).
    fn world(&self, i: u32, j: u32) -> DVec2 {
        DVec2::new(
            self.min.x + (i as f64 + 0.5) / self.ppm,
            self.max_y - (j as f64 + 0.5) / self.ppm,
        )
    }

    fn dot(&mut self, c: DVec2, radius_px: f64, colour: Rgb<u8>) {
        let r = radius_px.max(0.5);
        let (w, h) = (self.img.width() as i64, self.img.height() as i64);
        let (x0, x1) = ((c.x - r).floor() as i64, (c.x + r).ceil() as i64);
        let (y0, y1) = ((c.y - r).floor() as i64, (c.y + r).ceil() as i64);
        for y in y0.max(0)..=y1.min(h - 1) {
            for x in x0.max(0)..=x1.min(w - 1) {
                let d = DVec2::new(x as f64 + 0.5, y as f64 + 0.5) - c;
                if d.length_squared() <= r * r {
                    self.img.put_pixel(x as u32, y as u32, colour);
                }
            }
        }
    }

    fn line(&mut self, a: DVec2, b: DVec2, width_px: f64, colour: Rgb<u8>) {
        let (pa, pb) = (self.px(a), self.px(b));
        let steps = ((pb - pa).length() * 2.0).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let p = pa + (pb - pa) * (k as f64 / steps as f64);
            self.dot(p, width_px * 0.5, colour);
        }
    }

    fn polyline(&mut self, pts: &[DVec2], closed: bool, width_px: f64, colour: Rgb<u8>) {
        for w in pts.windows(2) {
            self.line(w[0], w[1], width_px, colour);
        }
        if closed && pts.len() > 2 {
            self.line(pts[pts.len() - 1], pts[0], width_px, colour);
        }
    }
}

fn render_world(world: &World, path: &Path, ppm: f64) -> Result<(), WorldError> {
    let fail = |message: String| WorldError::Render {
        path: path.display().to_string(),
        message,
    };
    if !(ppm > 0.0 && ppm.is_finite()) {
        return Err(fail(format!("pixels per metre must be > 0, got {ppm}")));
    }
    let (mut min, mut max) = world.geometry.bounds();
    let start = world.start.position();
    let extra = world
        .routes
        .values()
        .flatten()
        .chain(world.mapping_route.iter())
        .chain(world.people.iter().flat_map(|p| p.path.iter()))
        .chain(std::iter::once(&start));
    for p in extra {
        min = min.min(*p);
        max = max.max(*p);
    }
    min -= DVec2::splat(MARGIN);
    max += DVec2::splat(MARGIN);
    let extent = max - min;
    let size = extent * ppm;
    let pixels = size.x.ceil().max(1.0) * size.y.ceil().max(1.0);
    if pixels.is_nan() || pixels > MAX_RENDER_PIXELS {
        let most = (MAX_RENDER_PIXELS / (extent.x * extent.y)).sqrt();
        return Err(fail(format!(
            "the world spans {} x {} m; at {} pixels per metre the image would have {} x {} = {} \
             pixels, more than the limit of {} (sim::render::MAX_RENDER_PIXELS); use at most {} pixels \
             per metre",
            compact(extent.x),
            compact(extent.y),
            compact(ppm),
            compact(size.x.ceil()),
            compact(size.y.ceil()),
            compact(pixels),
            compact(MAX_RENDER_PIXELS),
            compact((most * 1000.0).floor() / 1000.0)
        )));
    }
    let (w, h) = (size.x.ceil().max(1.0) as u32, size.y.ceil().max(1.0) as u32);
    let mut c = Canvas {
        img: RgbImage::from_pixel(w, h, WHITE),
        min,
        max_y: max.y,
        ppm,
    };
    let geometry = &world.geometry;
    for (shape, kind) in geometry.shapes().iter().zip(geometry.kinds()) {
        let colour = match kind {
            SolidKind::Wall | SolidKind::Glass => WALL,
            SolidKind::Furniture => FURNITURE,
            SolidKind::MapCell => MAP_CELL,
        };
        let b = shape.aabb();
        let (p0, p1) = (
            c.px(DVec2::new(b.min.x, b.max.y)),
            c.px(DVec2::new(b.max.x, b.min.y)),
        );
        let i0 = p0.x.floor().max(0.0) as u32;
        let j0 = p0.y.floor().max(0.0) as u32;
        let i1 = (p1.x.ceil() as u32).min(w);
        let j1 = (p1.y.ceil() as u32).min(h);
        // Half a pixel of slack keeps thin solids visible.
        let slack = 0.5 / ppm;
        for j in j0..j1 {
            for i in i0..i1 {
                if shape.signed_distance(c.world(i, j)) <= slack {
                    c.img.put_pixel(i, j, colour);
                }
            }
        }
    }
    let lw = (ppm * 0.04).clamp(1.0, 6.0);
    for (k, route) in world.routes.values().enumerate() {
        let colour = ROUTE_COLOURS[k % ROUTE_COLOURS.len()];
        c.polyline(route, false, lw, colour);
        for p in route {
            let q = c.px(*p);
            c.dot(q, lw * 1.5, colour);
        }
    }
    c.polyline(&world.mapping_route, false, lw, MAPPING);
    for p in &world.people {
        c.polyline(&p.path, p.looped, lw, PERSON);
        let q = c.px(p.path[0]);
        c.dot(q, p.radius * ppm, PERSON);
    }
    let s = world.start;
    let sp = s.position();
    let q = c.px(sp);
    c.dot(q, (0.2 * ppm).max(3.0), START);
    let head = sp + DVec2::new(libm::cos(s.yaw), libm::sin(s.yaw)) * 0.5;
    c.line(sp, head, lw * 1.5, START);
    c.img
        .save_with_format(path, ImageFormat::Png)
        .map_err(|e| fail(e.to_string()))
}
