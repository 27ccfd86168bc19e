//! Reuse of large feature-map buffers across layers and frames.
//!
//! A large network's feature maps are tens of megabytes each. glibc serves every allocation
//! above 32 MiB with a fresh `mmap` and unmaps it on free, and trims freed memory at the top of
//! its heap, so each frame paid one page fault (and the kernel's zeroing) per 4 KiB of most
//! large maps: about 48,000 faults per forward pass of the 4-head YOLOv4 at 608, 5-7% of its
//! time on a 2-core machine. A [`BufferPool`] keeps the buffers that a network's layers free and
//! hands them to the next layers and frames instead.
//!
//! The pool is installed for the current thread while a network runs ([`BufferPool::install`]);
//! the fused CPU kernels take their output buffers from it ([`buffer`]) and give back inputs
//! they were the last owner of ([`recycle`]). With no pool installed, [`buffer`] is a plain
//! allocation and [`recycle`] a plain drop, so the kernels work the same outside a network.

use std::cell::RefCell;
use std::sync::{Arc, Mutex};

use burn::tensor::Tensor;

/// Buffers smaller than this many floats (4 KiB, a page) are left to the allocator. Larger ones
/// go through the pool, small networks' maps too: glibc serves allocations above its `mmap`
/// threshold (128 KiB to begin with) with fresh pages and trims freed memory at the top of its
/// heaps, so a map of a few hundred KiB could be faulted in again pass after pass, depending on
/// the order of the process's earlier allocations. With 256 KiB here, a chain of 1x1,
/// depthwise and 1x1 layers on 20 x 20 x 136 maps (218 KiB; 2 threads, 20 ms idle before each
/// pass, on the Zen 4 VM) took 1.35-2.31 ms a pass in 13 of 14 fresh processes, with 165-420
/// page faults a pass (and the TLB shootdowns of unmapping between two threads), and 0.81 ms
/// in the fourteenth; from 4 KiB, 0.81-0.89 ms in all 14, with 1-3 faults a pass.
const MIN_POOLED_FLOATS: usize = 1 << 10;

/// At most this many free buffers are kept; a pass of the largest darknet networks frees fewer
/// distinct buffers than this (yolo-fastest-1.1's 130 layers leave 14 in the pool, yolov4-tiny's
/// 8), so the bound only stops pathological growth.
const MAX_POOLED_BUFFERS: usize = 48;

/// Free `f32` buffers of one network, shared by the threads that run it.
#[derive(Debug, Default)]
pub struct BufferPool {
    free: Mutex<Free>,
}

/// The free buffers, each with the pass that gave it back, and the number of passes so far.
#[derive(Debug, Default)]
struct Free {
    buffers: Vec<(Vec<f32>, u64)>,
    passes: u64,
}

thread_local! {
    static CURRENT: RefCell<Option<Arc<BufferPool>>> = const { RefCell::new(None) };
}

impl BufferPool {
    /// An empty pool.
    #[cfg(test)]
    pub fn new() -> Self {
        Self::default()
    }

    /// Runs `f` (a pass) with this pool as the current thread's buffer source, then restores
    /// the previous one (pools nest, e.g. when a rayon worker picks up another network's pass).
    ///
    /// Buffers that no layer took during the whole previous pass are freed first: each frame's
    /// input comes in a buffer of the caller's and is given to the pool after the first layer,
    /// and where no map of the network has a size that buffer serves (see [`Self::take`]),
    /// every frame would leave one more of them held.
    pub fn install<R>(self: &Arc<Self>, f: impl FnOnce() -> R) -> R {
        {
            let mut free = self.lock();
            free.passes += 1;
            let pass = free.passes;
            free.buffers.retain(|&(_, given)| given + 1 >= pass);
        }
        struct Restore(Option<Arc<BufferPool>>);
        impl Drop for Restore {
            fn drop(&mut self) {
                let previous = self.0.take();
                CURRENT.with(|c| *c.borrow_mut() = previous);
            }
        }
        let previous = CURRENT.with(|c| c.borrow_mut().replace(Arc::clone(self)));
        let _restore = Restore(previous);
        f()
    }

    /// Number of free buffers held and their total capacity in bytes.
    #[cfg(test)]
    pub fn held(&self) -> (usize, usize) {
        let free = self.lock();
        let bytes = free.buffers.iter().map(|(v, _)| v.capacity() * 4).sum();
        (free.buffers.len(), bytes)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Free> {
        // A panic while holding the lock cannot leave the list inconsistent (push, remove and
        // retain only).
        self.free
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The smallest free buffer of at least `len` floats and at most four times that, emptied
    /// (a larger ratio lets fewer fresh buffers be allocated in the first frame: 459 MB instead
    /// of 474 MB peak for the 4-head YOLOv4 at 608).
    fn take(&self, len: usize) -> Option<Vec<f32>> {
        let mut free = self.lock();
        let best = free
            .buffers
            .iter()
            .enumerate()
            .filter(|(_, (v, _))| v.capacity() >= len && v.capacity() / 4 <= len)
            .min_by_key(|(_, (v, _))| v.capacity())
            .map(|(i, _)| i)?;
        let (mut v, _) = free.buffers.swap_remove(best);
        v.clear();
        Some(v)
    }

    fn give(&self, v: Vec<f32>) {
        if v.capacity() < MIN_POOLED_FLOATS {
            return;
        }
        let mut free = self.lock();
        if free.buffers.len() < MAX_POOLED_BUFFERS {
            let pass = free.passes;
            free.buffers.push((v, pass));
        }
    }
}

/// An empty vector with room for `len` floats: a free buffer of the current thread's pool when
/// one fits, else a new allocation.
pub fn buffer(len: usize) -> Vec<f32> {
    if len >= MIN_POOLED_FLOATS
        && let Some(v) = CURRENT.with(|c| c.borrow().as_ref().and_then(|p| p.take(len)))
    {
        return v;
    }
    Vec::with_capacity(len)
}

/// Gives `v` to the current thread's pool (or drops it when there is none).
pub fn give_back(v: Vec<f32>) {
    CURRENT.with(|c| match c.borrow().as_ref() {
        Some(pool) => pool.give(v),
        None => drop(v),
    });
}

/// Drops `t`, giving its buffer to the current thread's pool when `t` was the last owner of a
/// contiguous `f32` flex buffer (or bf16 map). Tensors still shared (by a route that reads them later, or by
/// the caller) or on other backends are simply dropped.
pub fn recycle<const D: usize>(t: Tensor<D>) {
    #[cfg(feature = "flex")]
    {
        if !crate::nn::cpu::is_flex(&t) || CURRENT.with(|c| c.borrow().is_none()) {
            return;
        }
        if let Ok(p) = t.try_into_primitive::<burn_flex::Flex>()
            && let Ok(v) = owned_floats(p)
        {
            give_back(v);
        }
    }
    #[cfg(not(feature = "flex"))]
    drop(t);
}

/// The floats of `p` as a `Vec` without copying, when `p` is the last owner of a contiguous
/// `f32` (or bf16 map, see `cpu_maps`) buffer starting at offset 0 that was allocated as
/// `f32`s; `p` itself otherwise.
#[cfg(feature = "flex")]
pub(crate) fn owned_floats(p: burn_flex::FlexTensor) -> Result<Vec<f32>, burn_flex::FlexTensor> {
    let dtype = p.dtype();
    if !matches!(dtype, burn::tensor::DType::F32 | burn::tensor::DType::BF16)
        || !p.is_unique()
        || !p.is_contiguous()
        || p.layout().start_offset() != 0
    {
        return Err(p);
    }
    let layout = p.layout().clone();
    // Unique, contiguous and at offset 0: no copy on either conversion.
    p.into_data()
        .into_bytes()
        .try_into_vec::<f32>()
        .map_err(|bytes| burn_flex::FlexTensor::new(bytes, layout, dtype))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_are_reused_only_inside_an_installed_pool() {
        let pool = Arc::new(BufferPool::new());
        let n = MIN_POOLED_FLOATS * 8;
        // Outside the pool: nothing is kept.
        give_back(Vec::with_capacity(n));
        assert_eq!(pool.held().0, 0);
        pool.install(|| {
            let v = buffer(n);
            let ptr = v.as_ptr();
            give_back(v);
            assert_eq!(pool.held(), (1, n * 4));
            // A request that fits gets the same allocation back, emptied.
            let again = buffer(n - 10);
            assert_eq!((again.as_ptr(), again.len()), (ptr, 0));
            give_back(again);
            // Far smaller requests do not pin a large buffer.
            let small = buffer(n / 5);
            assert_ne!(small.as_ptr(), ptr);
            // Small buffers are not pooled.
            give_back(Vec::with_capacity(MIN_POOLED_FLOATS - 1));
            assert_eq!(pool.held().0, 1);
        });
        // Uninstalled again.
        assert!(CURRENT.with(|c| c.borrow().is_none()));
        assert_eq!(buffer(n).capacity(), n);
    }

    #[test]
    fn pools_nest_and_restore() {
        let (outer, inner) = (Arc::new(BufferPool::new()), Arc::new(BufferPool::new()));
        outer.install(|| {
            inner.install(|| give_back(Vec::with_capacity(MIN_POOLED_FLOATS)));
            give_back(Vec::with_capacity(MIN_POOLED_FLOATS));
        });
        assert_eq!((outer.held().0, inner.held().0), (1, 1));
    }

    /// A buffer that no request takes during a whole pass is freed when the next one starts;
    /// one taken and given back again stays.
    #[test]
    fn buffers_no_pass_takes_are_freed() {
        let pool = Arc::new(BufferPool::new());
        let (odd, used) = (MIN_POOLED_FLOATS * 3, MIN_POOLED_FLOATS * 16);
        pool.install(|| {
            give_back(Vec::with_capacity(odd));
            give_back(Vec::with_capacity(used));
        });
        assert_eq!(pool.held().0, 2);
        // The next pass takes the large one only: both are still there at its end.
        pool.install(|| give_back(buffer(used)));
        assert_eq!(pool.held(), (2, (odd + used) * 4));
        // The one after frees the buffer the whole previous pass left alone.
        pool.install(|| give_back(buffer(used)));
        assert_eq!(pool.held(), (1, used * 4));
    }

    #[test]
    fn the_pool_is_bounded() {
        let pool = Arc::new(BufferPool::new());
        pool.install(|| {
            for _ in 0..MAX_POOLED_BUFFERS + 5 {
                give_back(Vec::with_capacity(MIN_POOLED_FLOATS));
            }
        });
        assert_eq!(pool.held().0, MAX_POOLED_BUFFERS);
    }
}
