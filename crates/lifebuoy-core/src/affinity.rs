//! Worker threads bound each to its own CPUs, for the pool a forward pass runs on by default (see
//! [`crate::ExecutionPolicy::pin_threads`]).
//!
//! Linux's scheduler may leave two runnable threads of a pass on one CPU while another CPU is
//! idle: a worker woken by a thread of the same CPU often starts there, and it can take
//! milliseconds for the load balancer to move one. On the 2-core Zen 4 VM this happened to
//! whole processes (yolov4-tiny's passes 41-42 ms in some processes, 32.5-33 in others, the
//! same binary) and, with an idle gap of 20 ms before each pass (a camera's frame period), to
//! most passes of a small network in some minutes: yolo-fastest-1.1's layers then summed to
//! 4.5-7.0 ms on two threads, against 4.4-4.6 on one and 2.64-2.70 without the gap, and 2.84-2.92
//! with the gap once each worker was bound to its own CPU. Whole passes with the gap (which
//! also wake the sleeping workers), alternating with a process on rayon's global pool: 0.90
//! and 0.93 of its median time for yolo-fastest-1.1 (the two start orders, 100 passes each),
//! 0.99 and 1.00 for yolov4-tiny.

/// A rayon pool of `threads` workers, each bound to its own share of the CPUs this process may
/// run on when the pool is built (its affinity mask): with `n` CPUs and `threads <= n`, worker
/// `i` gets the `i`-th of `threads` consecutive, equal (within one) slices of them, one CPU each
/// where `threads == n`; with more workers than CPUs, worker `i` gets CPU `i % n`. So no two
/// workers share a CPU while another is free, and within its slice the scheduler still places
/// each worker where it likes (a container whose mask lists all of a large host's CPUs keeps
/// that freedom). On other systems than Linux, or where the mask cannot be read or set, the
/// workers are left where the scheduler puts them (the pool works the same).
pub fn pinned_thread_pool(
    threads: usize,
) -> Result<rayon::ThreadPool, rayon::ThreadPoolBuildError> {
    let cpus = allowed_cpus();
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("lifebuoy-{i}"))
        .start_handler(move |i| {
            let share = share(&cpus, i, threads);
            if !share.is_empty() {
                // Best effort: a worker left unbound still runs the pool's jobs.
                let _ = pin_current_thread(share);
            }
        })
        .build()
}

/// Worker `i`'s share of `cpus` among `threads` workers (see [`pinned_thread_pool`]).
fn share(cpus: &[usize], i: usize, threads: usize) -> &[usize] {
    let (n, threads) = (cpus.len(), threads.max(1));
    if n == 0 {
        return &[];
    }
    if threads > n {
        let at = i % n;
        return &cpus[at..at + 1];
    }
    &cpus[i * n / threads..(i + 1) * n / threads]
}

/// The process's pool for passes with the default policy: built at its first use, with as
/// many workers as rayon's global pool has (`RAYON_NUM_THREADS`, else one per core), pinned as
/// [`pinned_thread_pool`] pins them. `None` if it could not be built (the pass then runs on the
/// caller's pool).
pub(crate) fn default_pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    POOL.get_or_init(|| pinned_thread_pool(rayon::current_num_threads()).ok())
        .as_ref()
}

/// The CPUs in this thread's affinity mask, in order (empty where it cannot be read).
#[cfg(target_os = "linux")]
pub(crate) fn allowed_cpus() -> Vec<usize> {
    // SAFETY: `cpu_set_t` is a plain bit array, valid when zeroed.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: the kernel writes at most `size_of::<cpu_set_t>()` bytes to `set`.
    let read = unsafe { libc::sched_getaffinity(0, std::mem::size_of_val(&set), &mut set) };
    if read != 0 {
        return Vec::new();
    }
    (0..8 * std::mem::size_of_val(&set))
        // SAFETY: CPU_ISSET checks `cpu` against the set's size before reading it.
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect()
}

/// Binds the calling thread to `cpus`; whether the kernel accepted it.
#[cfg(target_os = "linux")]
fn pin_current_thread(cpus: &[usize]) -> bool {
    // SAFETY: as in `allowed_cpus`.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &cpu in cpus {
        // SAFETY: CPU_SET checks `cpu` against the set's size before writing it.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    // SAFETY: the kernel reads `size_of::<cpu_set_t>()` bytes of `set`.
    unsafe { libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set) == 0 }
}

#[cfg(not(target_os = "linux"))]
pub(crate) fn allowed_cpus() -> Vec<usize> {
    Vec::new()
}

#[cfg(not(target_os = "linux"))]
fn pin_current_thread(_cpus: &[usize]) -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each worker runs on the CPUs it was given: one each, cyclically, with more workers than
    /// CPUs; otherwise slices of the mask.
    #[cfg(target_os = "linux")]
    #[test]
    fn workers_are_bound_to_their_share_of_the_cpus() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        for threads in [1, cpus.len(), cpus.len() + 1] {
            let pool = pinned_thread_pool(threads).unwrap_or_else(|e| panic!("{e}"));
            let masks = pool.broadcast(|ctx| (ctx.index(), allowed_cpus()));
            assert_eq!(masks.len(), threads);
            for (i, mask) in masks {
                assert_eq!(mask, share(&cpus, i, threads), "worker {i} of {threads}");
            }
        }
        // The caller's own mask is left as it was.
        assert_eq!(allowed_cpus(), cpus);
    }

    /// The shares: disjoint, in order, covering the CPUs, within one CPU of each other.
    #[test]
    fn shares_split_the_cpus_evenly() {
        let cpus: Vec<usize> = (0..7).map(|c| 2 * c + 1).collect();
        assert_eq!(share(&cpus, 0, 1), &cpus[..]);
        assert_eq!(share(&cpus, 1, 2), &[7, 9, 11, 13][..]);
        for threads in 1..=7 {
            let all: Vec<usize> = (0..threads)
                .flat_map(|i| share(&cpus, i, threads).to_vec())
                .collect();
            assert_eq!(all, cpus, "{threads}");
            let sizes: Vec<usize> = (0..threads)
                .map(|i| share(&cpus, i, threads).len())
                .collect();
            assert!(sizes.iter().max().unwrap_or(&0) - sizes.iter().min().unwrap_or(&0) <= 1);
        }
        assert_eq!(share(&cpus, 9, 8), &[5][..]);
        assert_eq!(share(&[], 0, 2), &[] as &[usize]);
    }
}
