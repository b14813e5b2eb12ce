//! Limits on the coordinates of every world, map and route (shared by the
//! world parser, the map_server importer and routes).

/// Largest absolute map-frame coordinate accepted in a world, metres: every
/// point, centre, origin and waypoint must lie within 1,000 km of the origin
/// on both axes, and every solid (a wall with its thickness, a box with its
/// size, a disc with its radius, ...) within twice that. Real buildings are
/// far smaller; the `/map` limit ([`crate::world::MAP_RESOLUTION`]) is the tighter one
/// for their area.
pub const MAX_COORDINATE: f64 = 1e6;
