//! A corrupt CDR count must not make the decoder allocate more than the payload could hold.
//! A counting global allocator (per thread, only while a decode runs) records the largest single
//! allocation.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use logio::*;

struct Counting;

thread_local! {
    static TRACK: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    let _ = TRACK.try_with(|on| {
        if on.get() {
            let _ = LARGEST.try_with(|m| m.set(m.get().max(size)));
        }
    });
}

// SAFETY: forwards to the system allocator unchanged; only records sizes in thread-locals
// that need no allocation.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Largest single allocation made while decoding `bytes` as `M`, and the result.
fn largest_allocation<M: RosMessage>(bytes: &[u8]) -> (usize, Result<M, CdrError>) {
    LARGEST.with(|m| m.set(0));
    TRACK.with(|t| t.set(true));
    let r = decode::<M>(bytes);
    TRACK.with(|t| t.set(false));
    (LARGEST.with(|m| m.get()), r)
}

/// A payload of `n` bytes after a sequence count that claims as many elements as fit.
fn claimed_sequence(min_wire_size: usize, n: usize, fill: u8) -> Vec<u8> {
    let mut b = vec![0, 1, 0, 0];
    b.extend_from_slice(&((n / min_wire_size) as u32).to_le_bytes());
    b.resize(b.len() + n, fill);
    b
}

#[test]
fn a_corrupt_count_allocates_no_more_than_the_payload_holds() {
    let n = 1 << 20;
    // TFMessage: each TransformStamped takes 72 bytes at least on the wire but 112 in memory;
    // 0xff bytes make the first element's frame id length absurd, so decoding stops there
    let bytes = claimed_sequence(
        <TransformStamped as logio::cdr::CdrCodec>::MIN_WIRE_SIZE,
        n,
        0xff,
    );
    let (largest, r) = largest_allocation::<TFMessage>(&bytes);
    assert!(r.is_err());
    assert!(
        largest <= logio::cdr::MAX_PREALLOC_BYTES,
        "a {n}-byte payload made the decoder allocate {largest} bytes at once"
    );
    // the same for markers, whose in-memory size is a larger multiple of their wire size
    let bytes = claimed_sequence(<Marker as logio::cdr::CdrCodec>::MIN_WIRE_SIZE, n, 0xff);
    let (largest, r) = largest_allocation::<MarkerArray>(&bytes);
    assert!(r.is_err());
    assert!(largest <= logio::cdr::MAX_PREALLOC_BYTES, "{largest} bytes");
}

#[test]
fn sound_long_sequences_still_decode_past_the_preallocation() {
    let scan = LaserScan {
        ranges: (0..100_000).map(|k| k as f32 * 1e-3).collect(),
        ..Default::default()
    };
    let bytes = encode(&scan);
    let (_, r) = largest_allocation::<LaserScan>(&bytes);
    assert_eq!(r.unwrap(), scan);
}
