//! The campaign's PNG plots (plotters, bitmap backend; text through ab_glyph with the embedded
//! DejaVu Sans, so no system font library is needed):
//!
//! - `pso-descent.png`, `pso-tracking-*.png`: every particle's parameters per iteration and
//!   the best cost per iteration (the paper's Fig. 4, left and right);
//! - `gain-table.png`: Kp, Ki, Kd and beta over height x speed, the PSO cells in yellow and the
//!   network's interpolated cells in white (the paper's Table I);
//! - `nn-surfaces.png`: the network's outputs over the whole (height, speed) range as heat
//!   maps, with the PSO results as dots.

use std::path::Path;
use std::sync::Once;

use boatland::control::NnSchedule;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::campaign::CampaignResult;
use super::pso::PsoResult;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn register_font() -> Result<(), String> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).map_err(|_| "the embedded font does not parse".to_string());
    });
    result
}

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
}

const COLORS: [RGBColor; 5] = [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40), RGBColor(148, 103, 189)];

/// The paper's Fig. 4: one panel per parameter (every particle's position per iteration) and
/// one of the best cost per iteration.
///
/// # Errors
/// The file cannot be drawn or written.
pub fn pso_trajectories(path: &Path, title: &str, names: &[&str], r: &PsoResult) -> Result<(), String> {
    register_font()?;
    let e = err(path);
    let panels = names.len() + 1;
    let root = BitMapBackend::new(path, (900, 220 * panels as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(&e)?;
    let areas = root.split_evenly((panels, 1));
    let iters = r.generations.len().max(2) - 1;
    for (d, name) in names.iter().enumerate() {
        let vals = r.generations.iter().flat_map(|g| g.positions.iter().map(move |p| p[d]));
        let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
        let mut chart = ChartBuilder::on(&areas[d])
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(50)
            .build_cartesian_2d(0..iters, lo..hi)
            .map_err(&e)?;
        chart.configure_mesh().y_desc(*name).x_desc("iteration").label_style(("sans-serif", 13)).draw().map_err(&e)?;
        let particles = r.generations[0].positions.len();
        for i in 0..particles {
            let c = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(r.generations.iter().map(|g| (g.iteration, g.positions[i][d])), c.stroke_width(2)))
                .map_err(&e)?
                .label(format!("particle {}", i + 1))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
        }
        if d == 0 {
            chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).label_font(("sans-serif", 12)).draw().map_err(&e)?;
        }
    }
    let best: Vec<(usize, f64)> = r.generations.iter().map(|g| (g.iteration, g.best_cost)).collect();
    let (lo, hi) = best.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, v)| (a.min(*v), b.max(*v)));
    let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
    let mut chart = ChartBuilder::on(&areas[names.len()])
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(50)
        .build_cartesian_2d(0..iters, lo..hi)
        .map_err(&e)?;
    chart.configure_mesh().y_desc("best cost").x_desc("iteration").label_style(("sans-serif", 13)).draw().map_err(&e)?;
    chart.draw_series(LineSeries::new(best, BLACK.stroke_width(2))).map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// A colour from blue (0) through white to red (1).
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, s: f64| (a + (b - a) * s) as u8;
    if t < 0.5 {
        let s = t / 0.5;
        RGBColor(lerp(49.0, 247.0, s), lerp(54.0, 247.0, s), lerp(149.0, 247.0, s))
    } else {
        let s = (t - 0.5) / 0.5;
        RGBColor(lerp(247.0, 215.0, s), lerp(247.0, 48.0, s), lerp(247.0, 39.0, s))
    }
}

const OUTPUTS: [&str; 4] = ["Kp", "Ki", "Kd", "beta (s)"];

/// The paper's Table I: for each output, a table over (height, speed) with twice the grid's
/// resolution minus one; the PSO cells (yellow) hold the PSO results, the others (white) the
/// network's interpolation.
///
/// # Errors
/// The file cannot be drawn or written.
pub fn gain_table(path: &Path, c: &CampaignResult) -> Result<(), String> {
    register_font()?;
    let e = err(path);
    let refine = |v: &[f64]| -> Vec<(f64, bool)> {
        let mut out = Vec::new();
        for (i, x) in v.iter().enumerate() {
            if i > 0 {
                out.push(((v[i - 1] + x) / 2.0, false));
            }
            out.push((*x, true));
        }
        out
    };
    let hs = refine(&c.config.heights_m);
    let vs = refine(&c.config.speeds_mps);
    let cell_w = 62i32;
    let cell_h = 26i32;
    let panel_w = 90 + cell_w * vs.len() as i32;
    let panel_h = 60 + cell_h * hs.len() as i32;
    let root = BitMapBackend::new(path, ((panel_w * 2 + 20) as u32, (panel_h * 2 + 60) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root
        .titled("Gain table over height x boat speed (yellow: PSO, white: neural network)", ("sans-serif", 20))
        .map_err(&e)?;
    let areas = root.split_evenly((2, 2));
    let text = |s: &str, size: i32| Text::new(s.to_string(), (0, 0), ("sans-serif", size).into_font());
    for (k, area) in areas.iter().enumerate() {
        area.draw(&Text::new(OUTPUTS[k].to_string(), (8, 6), ("sans-serif", 18).into_font())).map_err(&e)?;
        area.draw(&Text::new("h (m) \\ v (m/s)".to_string(), (4, 34), ("sans-serif", 12).into_font())).map_err(&e)?;
        for (j, (v, _)) in vs.iter().enumerate() {
            let x = 90 + cell_w * j as i32;
            area.draw(&(EmptyElement::at((x + 14, 34)) + text(&format!("{v:.2}"), 13))).map_err(&e)?;
        }
        for (i, (h, h_pso)) in hs.iter().enumerate() {
            let y = 52 + cell_h * i as i32;
            area.draw(&(EmptyElement::at((20, y + 6)) + text(&format!("{h:.2}"), 13))).map_err(&e)?;
            for (j, (v, v_pso)) in vs.iter().enumerate() {
                let x = 90 + cell_w * j as i32;
                let pso = *h_pso && *v_pso;
                let value = if pso {
                    c.cells.iter().find(|cell| cell.height_m == *h && cell.boat_speed_mps == *v).map(|cell| cell.pso.best[k])
                } else {
                    None
                }
                .unwrap_or_else(|| c.network.evaluate(*h, *v)[k]);
                let fill = if pso { RGBColor(255, 230, 90) } else { WHITE };
                area.draw(&Rectangle::new([(x, y), (x + cell_w, y + cell_h)], fill.filled())).map_err(&e)?;
                area.draw(&Rectangle::new([(x, y), (x + cell_w, y + cell_h)], BLACK.stroke_width(1))).map_err(&e)?;
                area.draw(&(EmptyElement::at((x + 10, y + 6)) + text(&format!("{value:.3}"), 13))).map_err(&e)?;
            }
        }
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// The network's four outputs as heat maps over (height, speed), with the PSO results as dots
/// coloured on the same scale.
///
/// # Errors
/// The file cannot be drawn or written.
pub fn nn_surfaces(path: &Path, net: &NnSchedule, c: &CampaignResult) -> Result<(), String> {
    register_font()?;
    let e = err(path);
    let root = BitMapBackend::new(path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let root = root.titled("Neural-network gain schedule (dots: PSO results)", ("sans-serif", 20)).map_err(&e)?;
    let areas = root.split_evenly((2, 2));
    let [[h0, h1], [v0, v1]] = net.input_range;
    let n = 50;
    for (k, area) in areas.iter().enumerate() {
        let (lo, hi) = (net.output_range[0][k], net.output_range[1][k]);
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{} (blue {lo} .. red {hi})", OUTPUTS[k]), ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(40)
            .build_cartesian_2d(v0..v1, h0..h1)
            .map_err(&e)?;
        chart.configure_mesh().x_desc("boat speed (m/s)").y_desc("height (m)").label_style(("sans-serif", 12)).disable_mesh().draw().map_err(&e)?;
        let dv = (v1 - v0) / n as f64;
        let dh = (h1 - h0) / n as f64;
        chart
            .draw_series((0..n).flat_map(|i| (0..n).map(move |j| (i, j))).map(|(i, j)| {
                let v = v0 + dv * j as f64;
                let h = h0 + dh * i as f64;
                let val = net.evaluate(h + dh / 2.0, v + dv / 2.0)[k];
                Rectangle::new([(v, h), (v + dv, h + dh)], heat((val - lo) / (hi - lo)).filled())
            }))
            .map_err(&e)?;
        chart
            .draw_series(c.cells.iter().map(|cell| {
                let t = (cell.pso.best[k] - lo) / (hi - lo);
                EmptyElement::at((cell.boat_speed_mps, cell.height_m)) + Circle::new((0, 0), 6, heat(t).filled()) + Circle::new((0, 0), 6, BLACK.stroke_width(1))
            }))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// All the campaign's plots into `dir` (created if missing); returns the files written.
///
/// # Errors
/// The directory or a file cannot be written.
pub fn write_all(dir: &Path, c: &CampaignResult) -> Result<Vec<std::path::PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut files = Vec::new();
    let p = dir.join("pso-descent.png");
    pso_trajectories(&p, "Descent PSO (static deck): particles and best cost (paper Fig. 4, left)", &["Kp", "Ki", "Kd", "alpha"], &c.descent)?;
    files.push(p);
    // The tracking PSO of the grid's middle cell, and of its hardest corner (lowest, fastest).
    let mid = c.cells.len() / 2;
    let low_fast = c.cells.iter().position(|cell| cell.height_m == c.config.heights_m[0] && cell.boat_speed_mps == *c.config.speeds_mps.last().unwrap());
    for i in [Some(mid), low_fast].into_iter().flatten() {
        let cell = &c.cells[i];
        let p = dir.join(format!("pso-tracking-h{:.2}-v{:.2}.png", cell.height_m, cell.boat_speed_mps));
        let title = format!("Tracking PSO at h {:.2} m, boat {:.2} m/s (paper Fig. 4, right)", cell.height_m, cell.boat_speed_mps);
        pso_trajectories(&p, &title, &["Kp", "Ki", "Kd", "beta (s)"], &cell.pso)?;
        if !files.contains(&p) {
            files.push(p);
        }
    }
    let p = dir.join("gain-table.png");
    gain_table(&p, c)?;
    files.push(p);
    let p = dir.join("nn-surfaces.png");
    nn_surfaces(&p, &c.network, c)?;
    files.push(p);
    Ok(files)
}
