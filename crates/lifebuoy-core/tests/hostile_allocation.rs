//! Allocation is proportional to what a file really holds, not to what it claims: a counting
//! global allocator measures the peak memory of loading hostile inputs. One test function runs
//! the cases one after another, so no other test's allocations are counted.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

#[path = "hostile/png.rs"]
mod png;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use lifebuoy_core::darknet::weights::expected_len;
use lifebuoy_core::darknet::{NetworkSpec, WeightsHeader};
use lifebuoy_core::npy::read_npy;
use lifebuoy_core::preprocess::{ImageLimits, decode_image};
use lifebuoy_core::{DarknetNetwork, InputError, WeightsError, cpu_device};

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; the counters do not affect the allocations.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
        PEAK.fetch_max(now, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > layout.size() {
            let now = CURRENT.fetch_add(new_size - layout.size(), Ordering::Relaxed) + new_size
                - layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        } else {
            CURRENT.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Peak bytes allocated while `f` runs, above what was allocated before.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = CURRENT.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed).saturating_sub(before))
}

const MIB: usize = 1 << 20;

#[test]
fn hostile_inputs_allocate_what_they_hold_not_what_they_claim() {
    let device = cpu_device();
    // Warm the device up (thread pools, caches) outside the measurements.
    let _ = lifebuoy_core::Tensor::<1>::zeros([4], &device);

    // A cfg within the default limits: one conv with 2.1e9 parameters (8.5 GB), a 361 x 361
    // kernel on 64 channels of a 1 x 1 input.
    let cfg = "[net]\nwidth=1\nheight=1\nchannels=64\n\
        [convolutional]\nfilters=256\nsize=361\npad=1\n";
    let spec = NetworkSpec::from_cfg(cfg).unwrap();
    let claimed = expected_len(&spec, 20);
    assert_eq!(claimed, 20 + 4 * (256 + 256 * 64 * 361 * 361));
    // The stream holds the header, the biases and 1 MiB of the kernel.
    let mut stream = WeightsHeader::current(0).to_bytes();
    stream.resize(20 + 4 * 256 + MIB, 0);
    // Honest length: rejected before reading any layer.
    let (result, peak) = peak_during(|| {
        DarknetNetwork::load(spec.clone(), &stream[..], stream.len() as u64, &device).map(|_| ())
    });
    assert!(matches!(
        result,
        Err(WeightsError::Truncated { layer: 0, .. })
    ));
    assert!(peak < MIB, "honest short file: peak {peak} bytes");
    // Lying length (the one the cfg implies): the loader reads until the stream ends.
    let (result, peak) = peak_during(|| {
        DarknetNetwork::load(spec.clone(), &stream[..], claimed, &device).map(|_| ())
    });
    assert!(matches!(
        result,
        Err(WeightsError::Truncated { layer: 0, .. })
    ));
    assert!(
        peak < 16 * MIB,
        "claimed {claimed} bytes: peak {peak} bytes"
    );

    // Images that claim more than the limits allow.
    let limits = ImageLimits::default();
    let huge_png = png::png(&png::ihdr(100_000, 100_000, 8, 2), &[], &[0, 0, 0]);
    let (result, peak) = peak_during(|| decode_image(&huge_png, &limits));
    assert!(matches!(result, Err(InputError::ImageTooLarge { .. })));
    assert!(peak < MIB, "PNG 100000x100000: peak {peak} bytes");
    let wide_png = png::png(&png::ihdr(16_000, 16_000, 16, 6), &[], &[0, 0, 0]);
    let (result, peak) = peak_during(|| decode_image(&wide_png, &limits));
    assert!(matches!(result, Err(InputError::DecodeLimit { .. })));
    assert!(peak < MIB, "PNG 16000x16000x8 bytes: peak {peak} bytes");
    let jpeg = png::jpeg_claiming(16384, 16384);
    let (result, peak) = peak_during(|| decode_image(&jpeg, &limits));
    assert!(
        matches!(result, Err(InputError::DecodeLimit { .. })),
        "{result:?}"
    );
    assert!(peak < MIB, "JPEG 16384x16384: peak {peak} bytes");

    // An .npy header claiming 10^18 floats over 8 bytes of data.
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 1000000000), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    npy.extend_from_slice(&[0; 8]);
    let (result, peak) = peak_during(|| read_npy(&npy));
    assert!(result.is_err());
    assert!(peak < 64 * 1024, "npy: peak {peak} bytes");
}
