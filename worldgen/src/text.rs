//! A writer of world-file TOML (the format `sim::World` reads). Every number
//! is printed with a fixed number of decimals, so a seed gives the same bytes
//! on every machine.

use std::fmt::Write;

use sim::DVec2;

/// Millimetres: three decimals for lengths and coordinates (metres).
fn m(v: f64) -> String {
    // -0.000 and 0.000 print alike.
    let v = if v.abs() < 0.0005 { 0.0 } else { v };
    format!("{v:.3}")
}

/// Four decimals for angles (radians).
fn rad(v: f64) -> String {
    let v = if v.abs() < 0.00005 { 0.0 } else { v };
    format!("{v:.4}")
}

fn point(p: DVec2) -> String {
    format!("[{}, {}]", m(p.x), m(p.y))
}

fn points(ps: &[DVec2]) -> String {
    let inner: Vec<String> = ps.iter().map(|&p| point(p)).collect();
    format!("[{}]", inner.join(", "))
}

/// World-file text under construction: top-level keys first, then the
/// tables in the order they were added.
#[derive(Default)]
pub struct WorldText {
    head: String,
    tables: String,
}

impl WorldText {
    /// A world named `name`, with `comment` lines at the top of the file.
    pub fn new(name: &str, comment: &[String]) -> Self {
        let mut head = String::new();
        for line in comment {
            let _ = writeln!(head, "# {line}");
        }
        let _ = writeln!(head, "name = \"{name}\"");
        WorldText {
            head,
            tables: String::new(),
        }
    }

    /// The robot's start pose (map frame: x, y metres, yaw radians).
    pub fn start(&mut self, p: DVec2, yaw: f64) {
        let _ = writeln!(self.head, "start = [{}, {}, {}]", m(p.x), m(p.y), rad(yaw));
    }

    /// The mapping tour (replaces the generators' tours).
    pub fn mapping_route(&mut self, route: &[DVec2]) {
        let _ = writeln!(self.head, "mapping_route = {}", points(route));
    }

    /// An `[[office_row]]` generator (see `sim::generators::OfficeRow`).
    pub fn office_row(&mut self, row: &sim::generators::OfficeRow) {
        let sides = match row.sides {
            sim::generators::Sides::Left => "left",
            sim::generators::Sides::Right => "right",
            sim::generators::Sides::Both => "both",
        };
        let t = &mut self.tables;
        let _ = writeln!(t, "\n[[office_row]]");
        let _ = writeln!(t, "origin = {}", point(row.placement.origin));
        let _ = writeln!(t, "rotation = {}", rad(row.placement.rotation));
        let _ = writeln!(t, "count = {}", row.count);
        let _ = writeln!(
            t,
            "room_size = [{}, {}]",
            m(row.room_width),
            m(row.room_depth)
        );
        let _ = writeln!(t, "door_width = {}", m(row.door_width));
        let _ = writeln!(t, "corridor_width = {}", m(row.corridor_width));
        let _ = writeln!(t, "wall_thickness = {}", m(row.wall_thickness));
        let _ = writeln!(t, "sides = \"{sides}\"");
        let _ = writeln!(t, "closed_ends = {}", row.closed_ends);
    }

    /// A `[[wall]]` polyline (closed: back to the first point), of glass or
    /// not; thickness metres.
    pub fn wall(&mut self, pts: &[DVec2], closed: bool, thickness: f64, glass: bool) {
        let t = &mut self.tables;
        let _ = writeln!(t, "\n[[wall]]");
        let _ = writeln!(t, "points = {}", points(pts));
        if closed {
            let _ = writeln!(t, "closed = true");
        }
        let _ = writeln!(t, "thickness = {}", m(thickness));
        if glass {
            let _ = writeln!(t, "glass = true");
        }
    }

    /// A `[[box]]` or `[[circle]]` solid: centre, size [x, y] metres,
    /// rotation radians, radius metres; of glass or not.
    pub fn solid_box(&mut self, b: &Solid, glass: bool) {
        let t = &mut self.tables;
        match *b {
            Solid::Box {
                center,
                size,
                rotation,
            } => {
                let _ = writeln!(t, "\n[[box]]");
                let _ = writeln!(t, "center = {}", point(center));
                let _ = writeln!(t, "size = {}", point(size));
                if rotation != 0.0 {
                    let _ = writeln!(t, "rotation = {}", rad(rotation));
                }
            }
            Solid::Circle { center, radius } => {
                let _ = writeln!(t, "\n[[circle]]");
                let _ = writeln!(t, "center = {}", point(center));
                let _ = writeln!(t, "radius = {}", m(radius));
            }
        }
        if glass {
            let _ = writeln!(t, "glass = true");
        }
    }

    /// The whole file.
    pub fn finish(self) -> String {
        format!("{}{}", self.head, self.tables)
    }
}

/// `text` with a `[meta]` table of `keys` (values already written as TOML)
/// at its end.
pub fn with_meta(mut text: String, keys: &[(&str, String)]) -> String {
    text.push_str("\n[meta]\n");
    for (k, v) in keys {
        let _ = writeln!(text, "{k} = {v}");
    }
    text
}

/// A free-standing solid a family places (furniture, landmark, clutter,
/// pillar, shelf), in the `map` frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Solid {
    /// A box: centre and size (metres), rotation (radians).
    Box {
        center: DVec2,
        size: DVec2,
        rotation: f64,
    },
    /// A disc: centre and radius (metres).
    Circle { center: DVec2, radius: f64 },
}

impl Solid {
    /// An axis-aligned box.
    pub fn aligned(center: DVec2, size: DVec2) -> Solid {
        Solid::Box {
            center,
            size,
            rotation: 0.0,
        }
    }

    /// The centre, metres.
    pub fn center(&self) -> DVec2 {
        match *self {
            Solid::Box { center, .. } | Solid::Circle { center, .. } => center,
        }
    }

    /// Half the width and height of the axis-aligned box that holds the
    /// solid, metres.
    pub fn half_extent(&self) -> DVec2 {
        match *self {
            Solid::Box { size, rotation, .. } => {
                let (s, c) = (libm::sin(rotation).abs(), libm::cos(rotation).abs());
                DVec2::new(c * size.x + s * size.y, s * size.x + c * size.y) * 0.5
            }
            Solid::Circle { radius, .. } => DVec2::splat(radius),
        }
    }

    /// Radius of a disc that holds the solid, metres.
    pub fn reach(&self) -> f64 {
        match *self {
            Solid::Box { size, .. } => 0.5 * size.length(),
            Solid::Circle { radius, .. } => radius,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_with_fixed_decimals_and_no_negative_zero() {
        assert_eq!(m(1.0), "1.000");
        assert_eq!(m(-0.0001), "0.000");
        assert_eq!(m(2.34567), "2.346");
        assert_eq!(rad(-0.00001), "0.0000");
        let mut w = WorldText::new("w", &["a comment".into()]);
        w.start(DVec2::new(1.0, 2.0), 0.5);
        w.solid_box(
            &Solid::aligned(DVec2::new(1.0, 1.0), DVec2::new(0.4, 0.3)),
            false,
        );
        w.solid_box(
            &Solid::aligned(DVec2::new(2.0, 1.0), DVec2::new(1.2, 0.05)),
            true,
        );
        let text = w.finish();
        assert_eq!(
            text,
            "# a comment\nname = \"w\"\nstart = [1.000, 2.000, 0.5000]\n\n[[box]]\n\
             center = [1.000, 1.000]\nsize = [0.400, 0.300]\n\n[[box]]\n\
             center = [2.000, 1.000]\nsize = [1.200, 0.050]\nglass = true\n"
        );
    }
}
