//! Deterministic parallel building blocks: chunked reductions and disjoint writes.
//!
//! Reductions sum fixed-size chunks in parallel and combine the partial sums in chunk order, so
//! the result is bitwise the same for any number of threads.

use rayon::prelude::*;
use std::marker::PhantomData;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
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

/// Runs `f` on a thread of the current pool (the global one when called from outside any), with
/// the pool's other threads looking for work without pause until `f` returns.
///
/// A step is hundreds of short parallel loops (a PCG iteration alone forks about fifteen) with
/// serial stretches between them (the coarse multigrid levels, prefix sums). Idle, a rayon
/// worker soon goes to sleep, and on a virtual machine waking it (and then the thread that
/// waits for it) costs tens of microseconds, as much as a short loop's whole parallel part. The
/// other threads therefore spin here, each stealing the loops' halves as soon as they are
/// forked, as an OpenMP team waits actively between its parallel regions. Scheduling only:
/// results are unchanged.
pub fn on_busy_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| {
        let Some(me) = rayon::current_thread_index() else {
            return f();
        };
        if rayon::current_num_threads() < 2 {
            return f();
        }
        /// Sets the flag when dropped, also when `f` panics: the spinners always stop.
        struct Stop(Arc<AtomicBool>);
        impl Drop for Stop {
            fn drop(&mut self) {
                self.0.store(true, Ordering::Release);
            }
        }
        let stop = Stop(Arc::new(AtomicBool::new(false)));
        let done = Arc::clone(&stop.0);
        // One task per thread, each run by its own thread only (the caller's returns at once).
        rayon::spawn_broadcast(move |ctx| {
            if ctx.index() == me {
                return;
            }
            while !done.load(Ordering::Acquire) {
                if rayon::yield_now() == Some(rayon::Yield::Idle) {
                    for _ in 0..SPIN_PAUSES {
                        std::hint::spin_loop();
                    }
                }
            }
        });
        f()
    })
}

/// Pause instructions between two looks for work of a spinning thread (see [`on_busy_pool`]):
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
        let mut p = Vec::new();
        let plain = dot(&a, &a, &mut p);
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            // Nested, as a step inside a run would be; the loops' halves are stolen by the
            // spinning threads.
            let d = pool.install(|| on_busy_pool(|| on_busy_pool(|| dot(&a, &a, &mut Vec::new()))));
            assert_eq!(d.to_bits(), plain.to_bits());
            // A panic inside stops the spinners too: the pool still runs a loop on every
            // thread afterwards (a thread left spinning would never take its part).
            let caught =
                pool.install(|| std::panic::catch_unwind(|| on_busy_pool(|| panic!("inside"))));
            assert!(caught.is_err());
            let seen: std::collections::BTreeSet<usize> =
                pool.broadcast(|ctx| ctx.index()).into_iter().collect();
            assert_eq!(seen.len(), threads);
        }
        // From outside any pool: on the global one.
        assert_eq!(
            on_busy_pool(|| dot(&a, &a, &mut p)).to_bits(),
            plain.to_bits()
        );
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
