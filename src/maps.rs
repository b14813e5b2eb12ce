//! Map builders: the occupancy grid of the likelihood field and the exact
//! geometry of a world, in the map frame.

use crate::localizer::ExactMap;
use crate::ros;
use anyhow::{Result, bail};
use logio::msg::OccupancyGrid;
use mcl::GridMap;
use std::sync::Arc;

/// Converts a ROS occupancy grid (identity-orientation origin) into the filter's grid.
pub fn grid_from_msg(m: &OccupancyGrid) -> Result<GridMap> {
    let (ox, oy, oyaw) = m.info.origin.to_planar();
    if oyaw.abs() > 1e-6 {
        bail!("rotated occupancy-grid origins (yaw {oyaw} rad) are not supported");
    }
    Ok(GridMap::new(
        m.info.resolution as f64,
        ox,
        oy,
        m.info.width as usize,
        m.info.height as usize,
        m.data.clone(),
    )?)
}

/// The exact geometry of a world as distance and free-space functions.
pub fn exact_map(world: &sim::World) -> ExactMap {
    let geo = Arc::new(world.geometry.clone());
    let (lo, hi) = geo.bounds();
    let (g1, g2) = (geo.clone(), geo);
    ExactMap {
        distance: Arc::new(move |x, y| g1.signed_distance(sim::DVec2::new(x, y))),
        bounds: [lo.x, lo.y, hi.x, hi.y],
        free: Arc::new(move |x, y| g2.is_free(sim::DVec2::new(x, y), 0.2)),
    }
}

/// Rasterizes a world (or a map_server YAML loaded as a world) into a grid.
pub fn grid_from_world(world: &sim::World) -> Result<GridMap> {
    grid_from_msg(&ros::map_msg(world, 0))
}
