//! Every size key has a documented maximum, and the memory a localizer needs
//! is estimated before anything is allocated. Checked against the bytes really held, counted
//! with a global allocator in this test binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::localizer::{LocalizerBuildError, MAX_CELLS_LIMIT};
use fuzzyloc_core::lps::MAX_CAPACITY;
use fuzzyloc_core::map::{builtin, MAX_WALLS};
use fuzzyloc_core::{Localizer, LocalizerConfig, Map};

struct Counting;
static LIVE: AtomicU64 = AtomicU64::new(0);
static PEAK: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let now = LIVE.fetch_add(l.size() as u64, Ordering::Relaxed) + l.size() as u64;
        PEAK.fetch_max(now, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as u64, Ordering::Relaxed);
        System.dealloc(p, l)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The counters are global: the tests of this binary run one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn config() -> LocalizerConfig {
    LocalizerConfig::new(Pose2::new(0.2, 0.0, 0.0))
}

#[test]
fn the_estimate_bounds_what_a_localizer_holds() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for name in ["office", "basement"] {
        let map = builtin(name).unwrap();
        let est = Localizer::estimate_memory(&map, &config());
        let before = LIVE.load(Ordering::Relaxed);
        let loc = Localizer::new(map, config()).unwrap();
        let held = LIVE.load(Ordering::Relaxed) - before;
        assert_eq!(
            est.n_cells,
            (loc.grid().width() * loc.grid().height()) as u64,
            "{name}"
        );
        // An upper bound, and not a wild one.
        assert!(
            est.total_bytes >= held,
            "{name}: estimate {est} < held {held} B"
        );
        assert!(
            est.total_bytes <= 20 * held,
            "{name}: estimate {est} vs held {held} B"
        );
        eprintln!(
            "{name}: estimate {est}, held {:.1} MB",
            held as f64 / 1048576.0
        );
        drop(loc);
    }
}

#[test]
fn size_keys_beyond_their_maximum_are_refused_before_allocating() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let office = builtin("office").unwrap();
    for capacity in [0, MAX_CAPACITY + 1, 1_000_000_000] {
        let mut c = config();
        c.lps.capacity = capacity;
        let before = PEAK.load(Ordering::Relaxed);
        match Localizer::new(office.clone(), c) {
            Err(LocalizerBuildError::InvalidParameter { name, reason }) => {
                assert_eq!(name, "capacity");
                assert!(reason.contains("4096"), "{reason}");
            }
            other => panic!("capacity {capacity}: {other:?}"),
        }
        // Nothing near 192 GB was asked for.
        assert!(PEAK.load(Ordering::Relaxed) - before < 1 << 30);
    }
    let mut c = config();
    c.grid.build.max_cells = MAX_CELLS_LIMIT + 1;
    let e = Localizer::new(office.clone(), c).unwrap_err();
    assert!(
        matches!(
            e,
            LocalizerBuildError::InvalidParameter {
                name: "max_cells",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_map_with_too_many_walls_is_refused_at_load() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut text = String::from("walls = [\n");
    for i in 0..=MAX_WALLS {
        let x = (i % 1000) as f64 * 0.01;
        text.push_str(&format!("[{x}, 0, {x}, 1],\n"));
    }
    text.push_str("]\n");
    let e = Map::from_toml_str(&text, "huge.toml").unwrap_err();
    assert_eq!(e.entry.as_deref(), Some("walls"), "{e}");
    assert!(e.reason.contains("100000"), "{e}");
}

#[test]
fn an_absurd_cell_size_saturates_the_estimate_instead_of_overflowing() {
    // 1e-20 m cells: every count is beyond u64; the estimate saturates (no overflow panic in a
    // debug build, no wrap in a release one) and says "too much".
    let office = builtin("office").unwrap();
    let mut c = config();
    c.grid.build.cell_size_m = 1e-20;
    let est = Localizer::estimate_memory(&office, &c);
    assert_eq!(est.n_cells, u64::MAX);
    assert_eq!(est.total_bytes, u64::MAX, "{est}");
}
