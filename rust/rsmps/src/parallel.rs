//! Deterministic parallel building blocks: chunked reductions and disjoint writes.
//!
//! Reductions sum fixed-size chunks in parallel and combine the partial sums in chunk order, so
//! the result is bitwise the same for any number of threads.

use rayon::prelude::*;
use std::marker::PhantomData;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

/// Chunk length of every deterministic reduction.
pub const CHUNK: usize = 2048;

/// `Σ f(chunk)` over `0..n` cut into [`CHUNK`]-sized ranges, combined in order.
/// `partials` is scratch reused between calls (no allocation once warm).
pub fn sum_chunks(
    n: usize,
    partials: &mut Vec<f64>,
    f: impl Fn(Range<usize>) -> f64 + Sync + Send,
) -> f64 {
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| f(c * CHUNK..((c + 1) * CHUNK).min(n)))
        .collect_into_vec(partials);
    partials.iter().sum()
}

/// `a · b`, deterministic.
pub fn dot(a: &[f64], b: &[f64], partials: &mut Vec<f64>) -> f64 {
    assert_eq!(a.len(), b.len(), "dot: length mismatch");
    sum_chunks(a.len(), partials, |r| {
        a[r.clone()].iter().zip(&b[r]).map(|(x, y)| x * y).sum()
    })
}

/// `(a · b, a · c)` in one pass, each bitwise what [`dot`] gives (the same chunks, summed in
/// order from `-0.0` as `Iterator::sum` does).
pub fn dot2(a: &[f64], b: &[f64], c: &[f64], partials: &mut Vec<(f64, f64)>) -> (f64, f64) {
    assert!(
        a.len() == b.len() && a.len() == c.len(),
        "dot2: length mismatch"
    );
    (0..a.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|k| {
            let r = k * CHUNK..((k + 1) * CHUNK).min(a.len());
            let (a, b, c) = (&a[r.clone()], &b[r.clone()], &c[r]);
            let ab: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
            let ac: f64 = a.iter().zip(c).map(|(x, y)| x * y).sum();
            (ab, ac)
        })
        .collect_into_vec(partials);
    partials
        .iter()
        .fold((-0.0, -0.0), |(s, t), &(x, y)| (s + x, t + y))
}

/// A rayon pool that runs one caller's work at a time ([`BusyPool::run`] takes `&mut self`, and
/// the pool is not reachable otherwise), with its other threads spinning for work meanwhile.
///
/// A step is hundreds of short parallel loops (a PCG iteration alone forks about fifteen) with
/// serial stretches between them (the coarse multigrid levels, prefix sums). Idle, a rayon
/// worker soon goes to sleep, and on a virtual machine waking it (and then the thread that
/// waits for it) costs tens of microseconds, as much as a short loop's whole parallel part. In
/// [`BusyPool::run`] the other threads therefore spin, each stealing the loops' halves as soon
/// as they are forked, as an OpenMP team waits actively between its parallel regions.
/// Scheduling only: results are unchanged.
///
/// Why a pool of its own: a spinning thread that took its spinning task while in the middle of
/// other work (a half of another caller's loop, waiting inside it) would keep that work from
/// finishing until this caller's work ends, and two such callers can wait on each other for
/// ever. So the spinning is only for a pool with one caller, and the work starts only once
/// every other thread is in its spinning loop (then it takes the work's halves from inside
/// that loop, never the loop on top of a half).
#[derive(Debug)]
pub struct BusyPool {
    pool: rayon::ThreadPool,
}

impl BusyPool {
    /// A pool of `threads` threads (`None`: rayon's default, `RAYON_NUM_THREADS` or every CPU).
    pub fn new(threads: Option<usize>) -> Result<Self, rayon::ThreadPoolBuildError> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.unwrap_or(0))
            .build()?;
        Ok(BusyPool { pool })
    }

    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// Runs `f` on a thread of this pool, the other threads spinning for work until it returns
    /// (also when it panics).
    pub fn run<R: Send>(&mut self, f: impl FnOnce() -> R + Send) -> R {
        self.pool.install(|| {
            let others = rayon::current_num_threads() - 1;
            let me = rayon::current_thread_index().expect("install runs on the pool");
            if others == 0 {
                return f();
            }
            /// Sets `done` when dropped, also when `f` panics: the spinners always stop.
            struct Stop(Arc<Team>);
            impl Drop for Stop {
                fn drop(&mut self) {
                    self.0.done.store(true, Ordering::Release);
                }
            }
            let team = Arc::new(Team::default());
            let stop = Stop(Arc::clone(&team));
            let spinners = Arc::clone(&team);
            // One task per thread, each run by its own thread only (the caller's returns at once).
            rayon::spawn_broadcast(move |ctx| {
                if ctx.index() == me {
                    return;
                }
                spinners.started.fetch_add(1, Ordering::AcqRel);
                while !spinners.done.load(Ordering::Acquire) {
                    if rayon::yield_now() == Some(rayon::Yield::Idle) {
                        for _ in 0..SPIN_PAUSES {
                            std::hint::spin_loop();
                        }
                    }
                }
            });
            while stop.0.started.load(Ordering::Acquire) < others {
                std::hint::spin_loop();
            }
            f()
        })
    }
}

/// The state [`BusyPool::run`] shares with its spinning threads.
#[derive(Debug, Default)]
struct Team {
    started: AtomicUsize,
    done: AtomicBool,
}

/// Pause instructions between two looks for work of a spinning thread (see [`BusyPool`]):
/// a few hundred cycles, so that the looks do not crowd the deques they read.
const SPIN_PAUSES: usize = 8;

/// A mutable slice that parallel tasks write through at provably disjoint ranges.
pub struct DisjointSlice<'a, T> {
    ptr: *mut T,
    len: usize,
    _lifetime: PhantomData<&'a mut [T]>,
}

unsafe impl<T: Send> Send for DisjointSlice<'_, T> {}
unsafe impl<T: Send> Sync for DisjointSlice<'_, T> {}

impl<'a, T> DisjointSlice<'a, T> {
    pub fn new(slice: &'a mut [T]) -> Self {
        DisjointSlice {
            ptr: slice.as_mut_ptr(),
            len: slice.len(),
            _lifetime: PhantomData,
        }
    }

    /// The sub-slice `range`.
    ///
    /// # Safety
    /// No two live sub-slices handed out by this value may overlap.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn range(&self, range: Range<usize>) -> &mut [T] {
        assert!(
            range.start <= range.end && range.end <= self.len,
            "range out of bounds"
        );
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(range.start), range.len()) }
    }
}

/// Exclusive prefix sum of `counts` into `offsets` (`offsets.len() == counts.len() + 1`).
pub fn prefix_sum(counts: &[u32], offsets: &mut Vec<usize>) {
    offsets.clear();
    offsets.reserve(counts.len() + 1);
    let mut acc = 0usize;
    offsets.push(0);
    for &c in counts {
        acc += c as usize;
        offsets.push(acc);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_pool_runs_the_work_and_stops_spinning() {
        let a: Vec<f64> = (0..100_003).map(|i| (i as f64 * 0.37).sin()).collect();
        let plain = dot(&a, &a, &mut Vec::new());
        for threads in [1, 2, 3] {
            let mut pool = BusyPool::new(Some(threads)).unwrap();
            assert_eq!(pool.threads(), threads);
            for _ in 0..200 {
                let d = pool.run(|| dot(&a, &a, &mut Vec::new()));
                assert_eq!(d.to_bits(), plain.to_bits());
            }
            // A panic inside reaches the caller, and the pool runs work afterwards.
            let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                pool.run(|| panic!("inside"))
            }));
            assert!(caught.is_err());
            assert_eq!(
                pool.run(|| dot(&a, &a, &mut Vec::new())).to_bits(),
                plain.to_bits()
            );
        }
    }

    /// Many busy pools driven at once from threads of their own, more threads than cores, all
    /// spinning: every run ends.
    #[test]
    fn busy_pools_side_by_side_all_finish() {
        let a: Vec<f64> = (0..50_000).map(|i| (i as f64 * 0.11).cos()).collect();
        let plain = dot(&a, &a, &mut Vec::new());
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    let mut pool = BusyPool::new(Some(2)).unwrap();
                    for _ in 0..300 {
                        let d = pool.run(|| dot(&a, &a, &mut Vec::new()));
                        assert_eq!(d.to_bits(), plain.to_bits());
                    }
                });
            }
        });
    }

    #[test]
    fn dot_is_the_same_for_any_pool() {
        let a: Vec<f64> = (0..100_003).map(|i| (i as f64 * 0.37).sin()).collect();
        let b: Vec<f64> = (0..100_003).map(|i| (i as f64 * 0.11).cos()).collect();
        let mut p = Vec::new();
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let three = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let d1 = one.install(|| dot(&a, &b, &mut p));
        let d3 = three.install(|| dot(&a, &b, &mut p));
        assert_eq!(d1.to_bits(), d3.to_bits());
        let exact: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((d1 - exact).abs() < 1e-9 * exact.abs().max(1.0));
        let c: Vec<f64> = (0..100_003).map(|i| (i as f64 * 0.05).sin()).collect();
        let mut q = Vec::new();
        let (ab, ac) = three.install(|| dot2(&a, &b, &c, &mut q));
        assert_eq!(ab.to_bits(), d1.to_bits());
        assert_eq!(ac.to_bits(), one.install(|| dot(&a, &c, &mut p)).to_bits());
    }
}
