//! The grid's cost against the map's area: criterion's medians of `cargo bench -p
//! fuzzyloc-core --bench grid` (full, global and tracking cycles, 1 and 2 threads, and the
//! streaming limit) against the number of cells, on log–log axes.
//!
//! ```text
//! cargo bench -p fuzzyloc-core --bench grid
//! cargo run --release -p fuzzyloc-cli --example grid_cost -- target/criterion docs/grid-cost.png
//! ```
//!
//! Each benchmark group (`<case>_t<threads>`) holds criterion's `<function>/new/estimates.json`
//! and the `case.json` the bench writes (cells, wall-table bytes). A group without them is
//! skipped with a note; no group at all is an error.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use fuzzyloc_cli::plot::{self, plotters::prelude::*};

/// One measured point: cells and the median time in milliseconds.
#[derive(Debug, Clone, Copy)]
struct Point {
    cells: f64,
    ms: f64,
}

/// The series drawn: benchmark function, thread count, label, colour, dashed.
const SERIES: [(&str, usize, &str, RGBColor, bool); 6] = [
    (
        "full",
        1,
        "full pass, 1 thread",
        RGBColor(31, 119, 180),
        false,
    ),
    (
        "full",
        2,
        "full pass, 2 threads (dashed)",
        RGBColor(31, 119, 180),
        true,
    ),
    (
        "global",
        1,
        "global, 1 thread",
        RGBColor(214, 39, 40),
        false,
    ),
    (
        "global",
        2,
        "global, 2 threads (dashed)",
        RGBColor(214, 39, 40),
        true,
    ),
    (
        "tracking",
        1,
        "tracking, 1 thread",
        RGBColor(44, 160, 44),
        false,
    ),
    (
        "stream",
        1,
        "streaming limit: one copy of the cells (dashed)",
        RGBColor(90, 90, 90),
        true,
    ),
];

/// A number at `pointer` (JSON pointer) in the JSON file at `path`.
fn json_number(path: &Path, pointer: &str) -> Result<f64> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    v.pointer(pointer)
        .and_then(|x| x.as_f64())
        .with_context(|| format!("{}: no number at {pointer}", path.display()))
}

/// Criterion's median of one benchmark, milliseconds.
fn median_ms(dir: &Path) -> Result<f64> {
    Ok(json_number(&dir.join("new/estimates.json"), "/median/point_estimate")? / 1e6)
}

/// The case's cell count, from the `case.json` the bench writes.
fn cells_of(group: &Path) -> Result<f64> {
    json_number(&group.join("case.json"), "/cells")
}

/// The points of one series over every case in `root`.
fn series(root: &Path, function: &str, threads: usize) -> Result<Vec<Point>> {
    let mut out = Vec::new();
    let suffix = format!("_t{threads}");
    for entry in std::fs::read_dir(root).with_context(|| format!("listing {}", root.display()))? {
        let group = entry?.path();
        let name = group.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if !name.ends_with(&suffix) || !group.join(function).is_dir() {
            continue;
        }
        // Every group of a case holds the same size; the single-thread one is read.
        let case = name.strip_suffix(&suffix).unwrap_or(name);
        let sized = root.join(format!("{case}_t1"));
        match (cells_of(&sized), median_ms(&group.join(function))) {
            (Ok(cells), Ok(ms)) => out.push(Point { cells, ms }),
            (Err(e), _) | (_, Err(e)) => eprintln!("grid_cost: skipping {name}/{function}: {e:#}"),
        }
    }
    out.sort_by(|a, b| a.cells.total_cmp(&b.cells));
    Ok(out)
}

/// `12 k`, `1.0 M`: cell counts as people say them.
fn si(v: f64) -> String {
    if v >= 1e6 {
        format!("{:.1} M", v / 1e6)
    } else if v >= 1e3 {
        format!("{:.0} k", v / 1e3)
    } else {
        format!("{v:.0}")
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [root, out] = args.as_slice() else {
        eprintln!("usage: grid_cost CRITERION_DIR OUT.png  (e.g. target/criterion grid-cost.png)");
        std::process::exit(2);
    };
    let root = PathBuf::from(root);
    let mut all = Vec::new();
    for (f, t, label, color, dashed) in SERIES {
        let pts = series(&root, f, t)?;
        if !pts.is_empty() {
            all.push((label, color, dashed, pts));
        }
    }
    if all.is_empty() {
        bail!(
            "no benchmark results with case sizes under {}: run `cargo bench -p fuzzyloc-core --bench grid` first",
            root.display()
        );
    }
    let pts = all.iter().flat_map(|s| s.3.iter());
    let (x0, x1) = pts.clone().fold((f64::MAX, 0f64), |a, p| {
        (a.0.min(p.cells), a.1.max(p.cells))
    });
    let (y0, y1) = pts.fold((f64::MAX, 0f64), |a, p| (a.0.min(p.ms), a.1.max(p.ms)));
    let img = plot::draw(1000, 700, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Grid cycle cost against map size (criterion medians)",
                plot::title_font(22),
            )
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (x0 / 1.5..x1 * 1.5).log_scale(),
                (y0 / 2.0..y1 * 2.0).log_scale(),
            )
            .map_err(plot::err)?;
        chart
            .configure_mesh()
            .x_desc("cells in the grid")
            .x_label_formatter(&|v| si(*v))
            .y_label_formatter(&|v| format!("{v}"))
            .y_desc("time per cycle (ms)")
            .label_style(plot::font(14))
            .axis_desc_style(plot::font(16))
            .draw()
            .map_err(plot::err)?;
        // The budget of one scan.
        chart
            .draw_series(LineSeries::new(
                [(x0 / 1.5, 18.0), (x1 * 1.5, 18.0)],
                BLACK.stroke_width(1),
            ))
            .map_err(plot::err)?
            .label("18 ms per scan (the paper's budget)")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
        for (label, color, dashed, pts) in &all {
            let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.cells, p.ms)).collect();
            let style = color.stroke_width(if *dashed { 1 } else { 2 });
            let s = if *dashed {
                chart.draw_series(DashedLineSeries::new(line.clone(), 6, 4, style))
            } else {
                chart.draw_series(LineSeries::new(line.clone(), style))
            };
            let c = *color;
            s.map_err(plot::err)?
                .label(*label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
            chart
                .draw_series(line.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(plot::err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(plot::font(14))
            .draw()
            .map_err(plot::err)?;
        Ok(())
    })?;
    img.save(out).with_context(|| format!("writing {out}"))?;
    println!("wrote {out} ({} series)", all.len());
    Ok(())
}
