//! Once an encoder has seen an image of a size, encoding more of them allocates nothing: the
//! scratch strips, coefficient batches and scan buffer are reused, and a cleared output `Vec`
//! keeps its capacity.
//!
//! Counting needs a global allocator, and implementing `GlobalAlloc` is `unsafe`: this test
//! file is the only place outside `src/simd.rs` that allows it. The allocator only counts and
//! hands every call to the system allocator unchanged.
#![allow(unsafe_code, clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use mm_jpeg::{Encoder, Image, Options};

struct Counting;

thread_local! {
    /// Allocations made on this thread while counting is on; `None` when off. Other tests'
    /// threads (none in this file today) are not counted.
    static ALLOCATIONS: Cell<Option<usize>> = const { Cell::new(None) };
}

fn count() {
    // `try_with`: the allocator may run while the thread's locals are being torn down.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get().map(|n| n + 1)));
}

// SAFETY: every method forwards to `System` with the caller's arguments, so `System`'s
// guarantees are this allocator's; counting touches only a thread-local `Cell` (const
// initialised, so reading it never allocates).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract for `alloc` is `System::alloc`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: `ptr` came from this allocator, that is from `System`, with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as for `realloc`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations `f` makes on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    ALLOCATIONS.with(|n| n.set(Some(0)));
    f();
    ALLOCATIONS.with(|n| n.replace(None)).unwrap_or(0)
}

fn pattern(width: usize, height: usize, channels: usize) -> Vec<u8> {
    (0..width * height * channels)
        .map(|i| {
            let (x, y, c) = ((i / channels) % width, i / channels / width, i % channels);
            (128.0 + 90.0 * ((x as f64 / 9.0 + c as f64).sin() * (y as f64 / 7.0).cos())) as u8
        })
        .collect()
}

#[test]
fn a_warm_encoder_allocates_nothing() {
    let (width, height) = (333, 217);
    let grey = pattern(width, height, 1);
    let rgb = pattern(width, height, 3);
    let deep: Vec<u16> = grey.iter().map(|&v| u16::from(v) << 4).collect();
    let (w, h) = (width as u32, height as u32);
    let restarts = Options {
        restart_interval: 3,
        ..Options::new(80)
    };
    let cases = [
        ("grey", Image::grey8(&grey, w, h), Options::new(80)),
        ("grey16", Image::grey16(&deep, w, h, 4), Options::new(80)),
        ("rgb 4:2:0", Image::rgb8(&rgb, w, h), Options::new(80)),
        ("rgb 4:4:4", Image::rgb8(&rgb, w, h), Options::new(95)),
        ("rgb restarts", Image::rgb8(&rgb, w, h), restarts),
    ];
    let mut encoder = Encoder::new();
    let mut out = Vec::new();
    // The first frame of each kind may allocate (it sizes the scratch).
    let first = allocations(|| {
        for (_, image, options) in &cases {
            out.clear();
            encoder.encode_with(image, options, &mut out).unwrap();
        }
    });
    assert!(first > 0, "the counter counts");
    for (name, image, options) in &cases {
        let n = allocations(|| {
            for _ in 0..3 {
                out.clear();
                encoder.encode_with(image, options, &mut out).unwrap();
            }
        });
        assert_eq!(n, 0, "{name}: {n} allocations in three warm frames");
    }
}
