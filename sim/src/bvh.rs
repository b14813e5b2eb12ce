//! A small flattened bounding-volume hierarchy over 2D axis-aligned boxes
//! (`f64`, metres, `map` frame), built with the surface-area heuristic
//! (perimeter in 2D).
//!
//! The tree only orders items; callers keep their own item arrays and reorder
//! them with [`Bvh::order`] so that every leaf covers a contiguous range.

use rapier2d::glamx::DVec2;

/// Axis-aligned box, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Aabb {
    pub min: DVec2,
    pub max: DVec2,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb {
        min: DVec2::splat(f64::INFINITY),
        max: DVec2::splat(f64::NEG_INFINITY),
    };

    pub fn union(self, o: Aabb) -> Aabb {
        Aabb {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
        }
    }

    pub fn grow(self, p: DVec2) -> Aabb {
        Aabb {
            min: self.min.min(p),
            max: self.max.max(p),
        }
    }

    pub fn inflate(self, r: f64) -> Aabb {
        Aabb {
            min: self.min - DVec2::splat(r),
            max: self.max + DVec2::splat(r),
        }
    }

    /// The four corners, counter-clockwise from `min`.
    pub fn corners(self) -> [DVec2; 4] {
        [
            self.min,
            DVec2::new(self.max.x, self.min.y),
            self.max,
            DVec2::new(self.min.x, self.max.y),
        ]
    }

    fn half_perimeter(self) -> f64 {
        let e = (self.max - self.min).max(DVec2::ZERO);
        e.x + e.y
    }

    pub fn center(self) -> DVec2 {
        (self.min + self.max) * 0.5
    }

    /// Euclidean distance from `p` to the box (0 inside).
    #[inline(always)]
    pub fn distance(self, p: DVec2) -> f64 {
        let d = (self.min - p).max(p - self.max).max(DVec2::ZERO);
        d.length()
    }
}

/// One flattened node. Internal nodes have `count == 0`; their left child is
/// the next node in the array and their right child is `index`. Leaves cover
/// items `index .. index + count` of the reordered item array.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Node {
    pub min: DVec2,
    pub max: DVec2,
    pub index: u32,
    pub count: u16,
    /// Split axis of an internal node (0 = x, 1 = y): the left child holds
    /// the items with smaller centroids along it.
    pub axis: u16,
}

/// A flattened BVH. `nodes[0]` is the root (if any).
#[derive(Clone, Debug, Default)]
pub(crate) struct Bvh {
    pub nodes: Vec<Node>,
    /// `order[k]` is the original index of the item stored at position `k`.
    pub order: Vec<u32>,
}

/// Traversal cost relative to one item test, for the SAH.
const TRAVERSAL_COST: f64 = 1.0;

impl Bvh {
    /// Build over `boxes`; leaves hold at most `max_leaf` items. Every node
    /// box is padded by `pad` metres so that rounding in slab tests can never
    /// reject an item that lies exactly on a node boundary.
    pub fn build(boxes: &[Aabb], max_leaf: usize, pad: f64) -> Bvh {
        let max_leaf = max_leaf.clamp(1, u16::MAX as usize);
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * boxes.len()),
            order: (0..boxes.len() as u32).collect(),
        };
        if boxes.is_empty() {
            return bvh;
        }
        let mut scratch = vec![0.0f64; boxes.len()];
        let n = boxes.len();
        bvh.build_rec(boxes, 0, n, max_leaf, pad, &mut scratch);
        bvh
    }

    fn build_rec(
        &mut self,
        boxes: &[Aabb],
        start: usize,
        end: usize,
        max_leaf: usize,
        pad: f64,
        scratch: &mut [f64],
    ) -> usize {
        let items = &mut self.order[start..end];
        let bounds = items
            .iter()
            .fold(Aabb::EMPTY, |b, &i| b.union(boxes[i as usize]));
        let node_index = self.nodes.len();
        self.nodes.push(Node {
            min: bounds.min - DVec2::splat(pad),
            max: bounds.max + DVec2::splat(pad),
            index: start as u32,
            count: (end - start).min(u16::MAX as usize) as u16,
            axis: 0,
        });
        let n = end - start;
        if n <= 1 {
            return node_index;
        }
        // Best SAH split over both axes (full sweep over sorted centroids).
        let mut best: Option<(f64, usize, usize)> = None; // cost, axis, split
        for axis in 0..2 {
            sort_by_centroid(items, boxes, axis);
            let left_area = &mut scratch[..n];
            let mut acc = Aabb::EMPTY;
            for (k, &i) in items.iter().enumerate() {
                acc = acc.union(boxes[i as usize]);
                left_area[k] = acc.half_perimeter();
            }
            let mut acc = Aabb::EMPTY;
            for k in (1..n).rev() {
                acc = acc.union(boxes[items[k] as usize]);
                let cost = left_area[k - 1] * k as f64 + acc.half_perimeter() * (n - k) as f64;
                if best.is_none_or(|(c, _, _)| cost < c) {
                    best = Some((cost, axis, k));
                }
            }
        }
        let (cost, axis, split) = best.expect("n >= 2");
        let parent_area = bounds.half_perimeter().max(f64::MIN_POSITIVE);
        let split_cost = TRAVERSAL_COST + cost / parent_area;
        if n <= max_leaf && split_cost >= n as f64 {
            return node_index;
        }
        if axis == 0 {
            sort_by_centroid(items, boxes, 0);
        }
        let mid = start + split;
        self.build_rec(boxes, start, mid, max_leaf, pad, scratch);
        let right = self.build_rec(boxes, mid, end, max_leaf, pad, scratch);
        let node = &mut self.nodes[node_index];
        node.count = 0;
        node.index = right as u32;
        node.axis = axis as u16;
        node_index
    }
}

fn sort_by_centroid(items: &mut [u32], boxes: &[Aabb], axis: usize) {
    // Ties are broken by the item index so that the build is deterministic.
    items.sort_by(|&a, &b| {
        let ca = boxes[a as usize].center()[axis];
        let cb = boxes[b as usize].center()[axis];
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_in_exactly_one_leaf_and_inside_its_box() {
        let boxes: Vec<Aabb> = (0..97)
            .map(|i| {
                let x = (i * 37 % 101) as f64 * 0.3;
                let y = (i * 53 % 89) as f64 * 0.2;
                Aabb {
                    min: DVec2::new(x, y),
                    max: DVec2::new(x + 0.5 + (i % 3) as f64, y + 0.1),
                }
            })
            .collect();
        let bvh = Bvh::build(&boxes, 4, 0.0);
        let mut seen = vec![0; boxes.len()];
        let everything = Aabb {
            min: DVec2::splat(f64::NEG_INFINITY),
            max: DVec2::splat(f64::INFINITY),
        };
        let mut stack = vec![(0usize, everything)];
        let mut leaves = 0;
        while let Some((ni, parent)) = stack.pop() {
            let node = bvh.nodes[ni];
            assert!(node.min.cmpge(parent.min).all() && node.max.cmple(parent.max).all());
            let b = Aabb {
                min: node.min,
                max: node.max,
            };
            if node.count > 0 {
                leaves += 1;
                assert!(node.count <= 4);
                for k in node.index..node.index + node.count as u32 {
                    let item = bvh.order[k as usize] as usize;
                    seen[item] += 1;
                    assert!(boxes[item].min.cmpge(b.min).all());
                    assert!(boxes[item].max.cmple(b.max).all());
                }
            } else {
                stack.push((ni + 1, b));
                stack.push((node.index as usize, b));
            }
        }
        assert!(leaves >= 97 / 4);
        assert!(seen.iter().all(|&c| c == 1));
    }
}
