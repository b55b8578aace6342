//! A fixed pool of worker threads for the grid's data-parallel passes.
//!
//! Why not rayon: a call from outside a rayon pool injects its job into a shared queue that
//! allocates a block every few dozen calls, and the localizer's contract is no allocation per
//! scan. This pool is made once (with the grid), allocates nothing per call, and runs one job
//! at a time: [`Workers::run`] hands out the item indices `0..n` to the workers and the calling
//! thread, each index exactly once, and returns when every item is done.
//!
//! Determinism is the callers' part, and it is simple: they partition the work into items that
//! do not depend on the thread count (bands of rows of a fixed height) and combine per-item
//! results in item order, so 1, 2 or 8 threads give the same bits.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

/// The job of one [`Workers::run`]: a borrowed closure with its lifetime erased. `run` does
/// not return before every worker is done with it.
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) + Sync + 'static));

// SAFETY: the pointee is `Sync`, and it outlives every use (see `Workers::run`).
unsafe impl Send for Job {}

struct State {
    generation: u64,
    job: Option<Job>,
    n_items: usize,
    /// Workers inside the current job. A worker enters only while the job is posted, so the
    /// caller never waits for a worker the scheduler has not woken yet: it takes the items
    /// itself, withdraws the job and waits for those inside only.
    active: usize,
    panicked: bool,
    shutdown: bool,
}

struct Shared {
    state: Mutex<State>,
    start: Condvar,
    done: Condvar,
    next: AtomicUsize,
}

/// Worker threads (none for a single-threaded pool: the caller does all the work).
pub struct Workers {
    threads: usize,
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
}

/// Why a pool could not be made.
#[derive(Debug, thiserror::Error)]
#[error("cannot start grid worker thread {index} of {threads}: {source}")]
pub struct PoolError {
    pub index: usize,
    pub threads: usize,
    #[source]
    pub source: std::io::Error,
}

impl Workers {
    /// A pool running jobs on `threads` threads in all (the caller plus `threads − 1`
    /// workers); 0 means the machine's available parallelism.
    pub fn new(threads: usize) -> Result<Workers, PoolError> {
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                generation: 0,
                job: None,
                n_items: 0,
                active: 0,
                panicked: false,
                shutdown: false,
            }),
            start: Condvar::new(),
            done: Condvar::new(),
            next: AtomicUsize::new(0),
        });
        let mut pool = Workers {
            threads,
            shared,
            handles: Vec::with_capacity(threads.saturating_sub(1)),
        };
        for index in 1..threads {
            let shared = Arc::clone(&pool.shared);
            let h = std::thread::Builder::new()
                .name(format!("fuzzyloc-grid-{index}"))
                .spawn(move || worker(&shared))
                .map_err(|source| PoolError {
                    index,
                    threads,
                    source,
                })?;
            pool.handles.push(h);
        }
        Ok(pool)
    }

    /// Threads that run a job, the caller included.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `f(i)` for every `i` in `0..n_items`, each exactly once, spread over the pool's
    /// threads; returns when all are done. Items must not depend on each other.
    pub fn run(&self, n_items: usize, f: &(dyn Fn(usize) + Sync)) {
        if self.handles.is_empty() || n_items <= 1 {
            (0..n_items).for_each(f);
            return;
        }
        // SAFETY: the erased reference is used only by workers that entered while the job was
        // posted; it is withdrawn below and `run` waits until none of them is left inside.
        let job = Job(unsafe {
            std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const (dyn Fn(usize) + Sync)>(
                f,
            )
        });
        {
            let mut st = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
            st.job = Some(job);
            st.n_items = n_items;
            st.generation = st.generation.wrapping_add(1);
            self.shared.next.store(0, Ordering::SeqCst);
            self.shared.start.notify_all();
        }
        // The caller's own items may panic too: the workers must be done with `f` before the
        // panic goes on.
        let mine = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            take_items(&self.shared.next, n_items, f)
        }));
        let mut st = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
        st.job = None;
        while st.active > 0 {
            st = self.shared.done.wait(st).unwrap_or_else(|e| e.into_inner());
        }
        let theirs = std::mem::take(&mut st.panicked);
        drop(st);
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        if theirs {
            panic!("a grid worker thread panicked");
        }
    }
}

fn take_items(next: &AtomicUsize, n_items: usize, f: &(dyn Fn(usize) + Sync)) {
    loop {
        let i = next.fetch_add(1, Ordering::Relaxed);
        if i >= n_items {
            return;
        }
        f(i);
    }
}

fn worker(shared: &Shared) {
    let mut seen = 0u64;
    loop {
        let (job, n_items) = {
            let mut st = shared.state.lock().unwrap_or_else(|e| e.into_inner());
            while st.generation == seen && !st.shutdown {
                st = shared.start.wait(st).unwrap_or_else(|e| e.into_inner());
            }
            if st.shutdown {
                return;
            }
            seen = st.generation;
            if st.job.is_some() {
                st.active += 1;
            }
            (st.job, st.n_items)
        };
        let Some(Job(f)) = job else {
            continue; // woken after the job was done and withdrawn
        };
        // SAFETY: `run` keeps the closure alive until this worker has left (`active`).
        let ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            take_items(&shared.next, n_items, unsafe { &*f })
        }))
        .is_ok();
        let mut st = shared.state.lock().unwrap_or_else(|e| e.into_inner());
        st.panicked |= !ok;
        st.active -= 1;
        if st.active == 0 {
            shared.done.notify_all();
        }
    }
}

impl Drop for Workers {
    fn drop(&mut self) {
        {
            let mut st = self.shared.state.lock().unwrap_or_else(|e| e.into_inner());
            st.shutdown = true;
            self.shared.start.notify_all();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

impl Clone for Workers {
    /// A new pool of the same size (threads are not shared between grids).
    fn clone(&self) -> Self {
        // The same size succeeded once; if the system refuses threads now, run on the caller.
        Workers::new(self.threads)
            .unwrap_or_else(|_| Workers::new(1).expect("a single-threaded pool starts no thread"))
    }
}

impl std::fmt::Debug for Workers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workers")
            .field("threads", &self.threads)
            .finish()
    }
}

/// A slice shared between the items of one [`Workers::run`], each item writing only its own
/// part of it.
pub(crate) struct SharedMut<T> {
    ptr: *mut T,
    len: usize,
}

// SAFETY: items write disjoint ranges (the callers' contract, see `range`).
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

impl<T> SharedMut<T> {
    pub(crate) fn new(s: &mut [T]) -> Self {
        Self {
            ptr: s.as_mut_ptr(),
            len: s.len(),
        }
    }
    /// The elements `[a, b)`.
    ///
    /// # Safety
    /// No two live references from this slice overlap, and the slice it was made from is
    /// not used otherwise while they live.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn range(&self, a: usize, b: usize) -> &mut [T] {
        assert!(a <= b && b <= self.len, "band {a}..{b} of {}", self.len);
        std::slice::from_raw_parts_mut(self.ptr.add(a), b - a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn every_item_runs_exactly_once_on_any_thread_count() {
        for threads in [1, 2, 3, 8] {
            let pool = Workers::new(threads).unwrap();
            assert_eq!(pool.threads(), threads);
            for n in [0, 1, 2, 7, 100] {
                let hits: Vec<AtomicU64> = (0..n).map(|_| AtomicU64::new(0)).collect();
                pool.run(n, &|i| {
                    hits[i].fetch_add(1, Ordering::Relaxed);
                });
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
            }
        }
    }

    #[test]
    fn disjoint_bands_are_written_in_parallel() {
        let pool = Workers::new(4).unwrap();
        let mut v = vec![0u32; 1000];
        let shared = SharedMut::new(&mut v);
        pool.run(10, &|i| {
            // SAFETY: item i owns [100 i, 100 i + 100).
            let band = unsafe { shared.range(100 * i, 100 * i + 100) };
            for (k, x) in band.iter_mut().enumerate() {
                *x = (100 * i + k) as u32;
            }
        });
        assert!(v.iter().enumerate().all(|(k, &x)| x == k as u32));
    }

    #[test]
    fn a_panicking_item_is_reported_to_the_caller_and_the_pool_goes_on() {
        let pool = Workers::new(2).unwrap();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool.run(16, &|i| assert!(i != 5, "item five"));
        }));
        assert!(r.is_err());
        let count = AtomicU64::new(0);
        pool.run(16, &|_| {
            count.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(count.load(Ordering::Relaxed), 16);
    }
}
