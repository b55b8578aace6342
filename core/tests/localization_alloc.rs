//! No allocation per scan once the localizer is built and warmed up (buffers sized at
//! construction): counted with a global allocator in this test binary.

#[path = "localization_sim.rs"]
mod sim;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::{Localizer, LocalizerConfig};
use sim::*;

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static BT: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.swap(false, Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
            if BT.load(Ordering::Relaxed) {
                // Debug aid: ALLOC_BT=1 prints where the first allocation came from.
                eprintln!("{}", std::backtrace::Backtrace::force_capture());
            } else {
                COUNTING.store(true, Ordering::Relaxed);
            }
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn handle_scan_does_not_allocate_after_warm_up() {
    // Both tests share the counter: run them in one test, one after the other.
    count_allocations(LocalizerConfig::new(mount()));
    // 5 cm cells on two threads: every pass large enough to run on the worker pool.
    let mut cfg = LocalizerConfig::new(mount());
    cfg.grid.build.cell_size_m = 0.05;
    cfg.grid.threads = 2;
    count_allocations(cfg);
}

fn count_allocations(cfg: LocalizerConfig) {
    ALLOCS.store(0, Ordering::Relaxed);
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut loc = Localizer::new(map.clone(), cfg).unwrap();
    let truth = trajectory(
        Pose2::new(1.2, 6.2, 0.0),
        &[(4.75, 6.2), (4.75, 4.4), (8.0, 4.4)],
        0.4,
        0.8,
    );
    let mut odo = Odometer::new(1);
    let mut laser = Laser::new(2);
    // Scans and odometry are generated up front so that only the localizer runs while counting.
    let mut inputs = Vec::new();
    for k in 1..truth.len() {
        let d = odo.measure(&truth[k - 1], &truth[k]);
        let scan = (k % SCAN_EVERY == 0).then(|| laser.scan(&map, &truth[k], k as u64));
        inputs.push((d, scan));
    }
    let warm = 400; // 40 scans: global localization done, buffers at their working size.
    for (d, scan) in &inputs[..warm] {
        loc.handle_odometry(*d).unwrap();
        if let Some(s) = scan {
            loc.handle_scan(s);
        }
    }
    BT.store(std::env::var_os("ALLOC_BT").is_some(), Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    let mut scans = 0;
    for (d, scan) in &inputs[warm..] {
        loc.handle_odometry(*d).unwrap();
        if let Some(s) = scan {
            loc.handle_scan(s);
            scans += 1;
        }
    }
    COUNTING.store(false, Ordering::Relaxed);
    assert!(scans > 60);
    assert_eq!(
        ALLOCS.load(Ordering::Relaxed),
        0,
        "allocations during {scans} scans"
    );
}
