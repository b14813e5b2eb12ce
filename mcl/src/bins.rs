//! Particles grouped by an integer (x, y, yaw) bin, for the estimate's
//! clusters and the mode floor's bins.
//!
//! A global search's particles lie in a few dense bins once its modes have
//! formed (80,000 particles in four bins, measured in the bench's steady
//! state), and in thousands while they are spread. Both users want the
//! bins in ascending key order; sorting every particle by its key costs
//! `n log n` comparisons whatever the number of bins, so [`rank_keys`]
//! finds the distinct keys with a hash map, sorts only those, and
//! [`group_by_rank`] places the particles by a counting sort. The result is
//! the order of a sort by (key, index), bit for bit.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::particles::map_index;

/// An (x, y, yaw) bin.
pub(crate) type BinKey = (i64, i64, i64);

/// Bin -> slot lookups (a fast hash: the keys are small integers, and no
/// result depends on the map's iteration order).
pub(crate) type BinMap = HashMap<BinKey, u32, BuildHasherDefault<BinHasher>>;

/// Multiply-rotate hasher for integer keys.
#[derive(Default)]
pub(crate) struct BinHasher(u64);

impl Hasher for BinHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(*b as u64);
        }
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(23) ^ v).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

/// The distinct entries of `keys` in ascending order, and the rank of each
/// entry's key among them (`distinct[rank[i]] == keys[i]`).
pub(crate) fn rank_keys(keys: &[BinKey]) -> (Vec<BinKey>, Vec<u32>) {
    rank_few_keys(keys, usize::MAX).expect("no bound on the distinct keys")
}

/// [`rank_keys`] while `keys` hold at most `max_distinct` distinct keys;
/// `None` (found out early, after at most `max_distinct + 1` of them) for
/// more, where a sort of all entries is cheaper.
pub(crate) fn rank_few_keys(
    keys: &[BinKey],
    max_distinct: usize,
) -> Option<(Vec<BinKey>, Vec<u32>)> {
    // Each key's id in order of first appearance. Copies of one particle
    // sit side by side after a resampling, so the previous key is checked
    // before the map.
    let mut first_seen: BinMap = BinMap::default();
    let mut seen: Vec<BinKey> = Vec::new();
    let mut id = Vec::with_capacity(keys.len());
    let mut last: Option<(BinKey, u32)> = None;
    for &k in keys {
        let i = match last {
            Some((lk, li)) if lk == k => li,
            _ => {
                let next = seen.len() as u32;
                let i = *first_seen.entry(k).or_insert(next);
                if i == next {
                    if seen.len() == max_distinct {
                        return None;
                    }
                    seen.push(k);
                }
                last = Some((k, i));
                i
            }
        };
        id.push(i);
    }
    let mut by_key: Vec<u32> = (0..seen.len() as u32).collect();
    by_key.sort_unstable_by_key(|&i| seen[i as usize]);
    let mut rank_of_id = vec![0u32; seen.len()];
    for (r, &i) in by_key.iter().enumerate() {
        rank_of_id[i as usize] = r as u32;
    }
    let distinct = by_key.iter().map(|&i| seen[i as usize]).collect();
    let rank = map_index(id.len(), |j| rank_of_id[id[j] as usize]);
    Some((distinct, rank))
}

/// The entries `0..rank.len()` grouped by rank (`bins` ranks in all), in
/// index order within a rank, and where each rank's group starts
/// (`bins + 1` offsets): group `b` is `order[start[b]..start[b + 1]]`.
pub(crate) fn group_by_rank(rank: &[u32], bins: usize) -> (Vec<usize>, Vec<usize>) {
    let mut start = vec![0usize; bins + 1];
    for &r in rank {
        start[r as usize + 1] += 1;
    }
    for b in 0..bins {
        start[b + 1] += start[b];
    }
    let mut next = start.clone();
    let mut order = vec![0usize; rank.len()];
    for (i, &r) in rank.iter().enumerate() {
        let slot = &mut next[r as usize];
        order[*slot] = i;
        *slot += 1;
    }
    (order, start)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{index_below, rng_from_seed};

    /// The slow, obvious reference: sort the indices by (key, index).
    fn sorted_order(keys: &[BinKey]) -> Vec<usize> {
        let mut order: Vec<usize> = (0..keys.len()).collect();
        order.sort_by_key(|&i| (keys[i], i));
        order
    }

    fn random_keys(n: usize, spread: i64, runs: bool, seed: u64) -> Vec<BinKey> {
        let mut rng = rng_from_seed(seed);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let mut draw = || index_below(&mut rng, 2 * spread as usize + 1) as i64 - spread;
            let k = (draw(), draw(), draw());
            let copies = if runs {
                1 + index_below(&mut rng, 6)
            } else {
                1
            };
            for _ in 0..copies.min(n - out.len()) {
                out.push(k);
            }
        }
        out
    }

    #[test]
    fn ranks_and_groups_match_a_sort_by_key_then_index() {
        let cases = [
            (0, 3, false),
            (1, 0, false),
            (500, 0, true),
            (2_000, 1, true),
            (5_000, 2, false),
            (20_000, 40, true),
            (20_000, 1_000_000_000, false),
        ];
        for (seed, &(n, spread, runs)) in cases.iter().enumerate() {
            let keys = random_keys(n, spread, runs, seed as u64);
            let (distinct, rank) = rank_keys(&keys);
            let mut want = keys.clone();
            want.sort_unstable();
            want.dedup();
            assert_eq!(distinct, want, "case {seed}");
            for (i, &r) in rank.iter().enumerate() {
                assert_eq!(distinct[r as usize], keys[i], "case {seed}, entry {i}");
            }
            let (order, start) = group_by_rank(&rank, distinct.len());
            assert_eq!(order, sorted_order(&keys), "case {seed}");
            assert_eq!(start.len(), distinct.len() + 1);
            assert_eq!(start[distinct.len()], n);
            for b in 0..distinct.len() {
                assert!(start[b] < start[b + 1], "case {seed}: empty group {b}");
                for &i in &order[start[b]..start[b + 1]] {
                    assert_eq!(keys[i], distinct[b]);
                }
            }
        }
    }

    #[test]
    fn a_bound_on_the_distinct_keys_gives_up_past_it() {
        let keys = random_keys(5_000, 3, true, 9);
        let full = rank_keys(&keys);
        let distinct = full.0.len();
        assert_eq!(rank_few_keys(&keys, distinct), Some(full));
        assert_eq!(rank_few_keys(&keys, distinct - 1), None);
        assert_eq!(rank_few_keys(&[], 0), Some((Vec::new(), Vec::new())));
    }

    #[test]
    fn extreme_keys_keep_their_order() {
        let keys = vec![
            (i64::MAX, 0, 0),
            (i64::MIN, 0, 0),
            (0, i64::MIN, i64::MAX),
            (i64::MIN, 0, 0),
            (0, i64::MIN, i64::MIN),
        ];
        let (distinct, rank) = rank_keys(&keys);
        assert_eq!(
            distinct,
            vec![
                (i64::MIN, 0, 0),
                (0, i64::MIN, i64::MIN),
                (0, i64::MIN, i64::MAX),
                (i64::MAX, 0, 0),
            ]
        );
        assert_eq!(rank, vec![3, 0, 2, 0, 1]);
        let (order, _) = group_by_rank(&rank, distinct.len());
        assert_eq!(order, sorted_order(&keys));
    }
}
