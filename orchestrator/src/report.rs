//! Figures and the summary of a mission directory, drawn from `results.json` and
//! `timings.json` alone (so `orchestrator report DIR` redraws them for any run):
//!
//! - `snapshot-tXXX.svg`: the mission at 0, 20, 60 and 120 s, at every failure time and at
//!   t_f, like the paper's Fig. 6: tasks as
//!   discs sized by their requirement, d_min circles (dashed), work positions (grey),
//!   obstacles (black), agents coloured by task and sized by their resource with their r_col
//!   circle, trails, failed agents as black crosses with black trails;
//! - `separation.svg`: each agent's distance to its nearest neighbour over time with r_col
//!   (Fig. 7);
//! - `rsi.svg`: each task's achieved RSI over time, with 1 (the requirement) marked;
//! - `summary.md`: outcome, a Table-4-style timing table, events, and links to the figures.

use std::fmt::Write as _;
use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use serde_json::Value;

/// Times of the snapshots (s) besides every failure time and t_f, when inside the mission.
const SNAPSHOTS: [f64; 4] = [0.0, 20.0, 60.0, 120.0];

fn palette(j: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    C[j % C.len()]
}
const VOID: RGBColor = RGBColor(150, 150, 150);

/// Reads a JSON file of the mission directory.
fn load(dir: &Path, name: &str) -> Result<Value, String> {
    let p = dir.join(name);
    let text =
        std::fs::read_to_string(&p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{} is not valid JSON: {e}", p.display()))
}

fn f(v: &Value, key: &str) -> Result<f64, String> {
    v.get(key)
        .and_then(Value::as_f64)
        .ok_or_else(|| format!("results: field `{key}` missing or not a number"))
}

fn arr<'a>(v: &'a Value, key: &str) -> Result<&'a Vec<Value>, String> {
    v.get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| format!("results: field `{key}` missing or not a list"))
}

fn pt(v: &Value) -> Result<(f64, f64), String> {
    match v.as_array().map(|a| a.as_slice()) {
        Some([x, y]) => Ok((
            x.as_f64().ok_or("results: a point is not numeric")?,
            y.as_f64().ok_or("results: a point is not numeric")?,
        )),
        _ => Err("results: a point is not [x, y]".into()),
    }
}

fn circle(c: (f64, f64), r: f64) -> Vec<(f64, f64)> {
    (0..=48)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 48.0;
            (c.0 + r * a.cos(), c.1 + r * a.sin())
        })
        .collect()
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Draws every figure and the summary into `dir`.
pub fn draw(dir: &Path) -> Result<(), String> {
    let r = load(dir, "results.json")?;
    let timings = load(dir, "timings.json").ok();
    let t_f = f(&r, "t_f")?;
    let mut made = Vec::new();
    let mut times: Vec<f64> = SNAPSHOTS.iter().copied().filter(|&t| t < t_f).collect();
    times.extend(arr(&r, "agents")?.iter().filter_map(gone_at));
    times.push(t_f);
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() < 0.5);
    for &t in &times {
        let name = format!("snapshot-t{:03}.svg", t.round() as i64);
        snapshot(&r, t, &dir.join(&name))?;
        made.push(name);
    }
    separation(&r, &dir.join("separation.svg"))?;
    rsi(&r, &dir.join("rsi.svg"))?;
    made.push("separation.svg".into());
    made.push("rsi.svg".into());
    let md = summary(&r, timings.as_ref(), &made)?;
    std::fs::write(dir.join("summary.md"), md).map_err(|e| format!("cannot write summary.md: {e}"))
}

/// When an agent left the airspace of the results: its failure, or where its flight
/// record ends (`unrecorded_from`); drawn alike, as gone.
fn gone_at(a: &serde_json::Value) -> Option<f64> {
    a["failed_at"]
        .as_f64()
        .or_else(|| a["unrecorded_from"].as_f64())
}

fn snapshot(r: &Value, t: f64, path: &Path) -> Result<(), String> {
    let tasks = arr(r, "tasks")?;
    let obstacles = arr(r, "obstacles")?;
    let agents = arr(r, "agents")?;
    let r_col = f(r, "r_col")?;
    let dt = f(r, "dt_sample")?;
    let k_now = (t / dt).round() as usize;
    // Extent: every sample, task and obstacle, with a margin; equal scales.
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut grow = |(x, y): (f64, f64), m: f64| {
        x0 = x0.min(x - m);
        x1 = x1.max(x + m);
        y0 = y0.min(y - m);
        y1 = y1.max(y + m);
    };
    for a in agents {
        for s in arr(a, "samples")? {
            grow(pt(&s["p"])?, r_col);
        }
    }
    for tk in tasks {
        grow(pt(&tk["center"])?, f(tk, "d_min")? * 2.5);
    }
    for o in obstacles {
        grow(pt(&o["center"])?, f(o, "radius")?);
    }
    let (w, h) = (1200u32, 800u32);
    let scale = ((x1 - x0) / f64::from(w - 80)).max((y1 - y0) / f64::from(h - 80));
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (hx, hy) = (
        scale * f64::from(w - 80) / 2.0,
        scale * f64::from(h - 80) / 2.0,
    );
    let root = SVGBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("t = {t:.0} s"), ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(cx - hx..cx + hx, cy - hy..cy + hy)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(err)?;
    let req_max = tasks
        .iter()
        .filter_map(|tk| tk["requirement"].as_f64())
        .fold(0.0, f64::max);
    for (j, tk) in tasks.iter().enumerate() {
        let c = pt(&tk["center"])?;
        let d_min = f(tk, "d_min")?;
        // Requirement-sized disc (area ∝ R_j; the largest has radius d_min / 2).
        let rad = 0.5 * d_min * (f(tk, "requirement")? / req_max).sqrt();
        chart
            .draw_series(std::iter::once(Polygon::new(
                circle(c, rad),
                palette(j).mix(0.35).filled(),
            )))
            .map_err(err)?;
        let ring = circle(c, d_min);
        chart
            .draw_series(
                ring.windows(2)
                    .step_by(2)
                    .map(|s| PathElement::new(vec![s[0], s[1]], BLACK.mix(0.6))),
            )
            .map_err(err)?;
        for p in arr(tk, "positions")? {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    circle(pt(p)?, 3.0),
                    RGBColor(170, 170, 170),
                )))
                .map_err(err)?;
        }
    }
    for o in obstacles {
        chart
            .draw_series(std::iter::once(Polygon::new(
                circle(pt(&o["center"])?, f(o, "radius")?),
                BLACK.mix(0.8).filled(),
            )))
            .map_err(err)?;
    }
    let res_max = agents
        .iter()
        .filter_map(|a| a["samples"].as_array()?.first()?["resource"].as_f64())
        .fold(0.0, f64::max);
    for a in agents {
        let samples = arr(a, "samples")?;
        if samples.is_empty() {
            continue;
        }
        let failed = gone_at(a);
        let upto = samples.len().min(k_now + 1);
        let trail: Vec<(f64, f64)> = samples[..upto]
            .iter()
            .map(|s| pt(&s["p"]))
            .collect::<Result<_, _>>()?;
        let last = &samples[upto - 1];
        let gone = failed.is_some_and(|tf| t >= tf);
        let colour = if gone {
            BLACK
        } else {
            last["task"].as_u64().map_or(VOID, |j| palette(j as usize))
        };
        chart
            .draw_series(
                trail
                    .iter()
                    .step_by(2)
                    .map(|&p| Circle::new(p, 1, colour.mix(0.5).filled())),
            )
            .map_err(err)?;
        let p = *trail.last().expect("a sample");
        if gone {
            let d = 6.0 * scale;
            chart
                .draw_series([
                    PathElement::new(
                        vec![(p.0 - d, p.1 - d), (p.0 + d, p.1 + d)],
                        BLACK.stroke_width(2),
                    ),
                    PathElement::new(
                        vec![(p.0 - d, p.1 + d), (p.0 + d, p.1 - d)],
                        BLACK.stroke_width(2),
                    ),
                ])
                .map_err(err)?;
            continue;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                circle(p, r_col),
                colour.mix(0.7),
            )))
            .map_err(err)?;
        let res = last["resource"].as_f64().unwrap_or(0.0);
        let px = (2.0 + 5.0 * (res / res_max.max(f64::MIN_POSITIVE))).round() as i32;
        chart
            .draw_series(std::iter::once(Circle::new(p, px, colour.filled())))
            .map_err(err)?;
    }
    root.present().map_err(err)
}

type TimeChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The frame of a chart over mission time.
struct Axes<'a> {
    caption: &'a str,
    /// [0, t_f] × [0, y_max].
    t_f: f64,
    y_max: f64,
    y_desc: &'a str,
    /// A horizontal reference line: its height, legend label and style.
    level: (f64, String, ShapeStyle),
    legend_at: Option<SeriesLabelPosition>,
}

/// A chart over mission time: `lines` draws the data, then the reference line with its
/// legend label, then the legend.
fn time_chart(
    path: &Path,
    axes: Axes,
    lines: impl FnOnce(&mut TimeChart) -> Result<(), String>,
) -> Result<(), String> {
    let Axes {
        caption,
        t_f,
        y_max,
        y_desc,
        level,
        legend_at,
    } = axes;
    let root = SVGBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_f, 0.0..y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .draw()
        .map_err(err)?;
    lines(&mut chart)?;
    let (y, label, style) = level;
    chart
        .draw_series(LineSeries::new(vec![(0.0, y), (t_f, y)], style))
        .map_err(err)?
        .label(label)
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    let mut labels = chart.configure_series_labels();
    if let Some(at) = legend_at {
        labels.position(at);
    }
    labels
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn separation(r: &Value, path: &Path) -> Result<(), String> {
    let series = arr(r, "series")?;
    let agents = arr(r, "agents")?;
    let r_col = f(r, "r_col")?;
    let t_f = f(r, "t_f")?;
    let mut y_max: f64 = 2.0 * r_col;
    for s in series {
        for v in arr(s, "nearest")?.iter().filter_map(Value::as_f64) {
            y_max = y_max.max(v);
        }
    }
    let y_max = y_max.min(10.0 * r_col);
    let axes = Axes {
        caption: "Distance to the nearest neighbour (Fig. 7)",
        t_f,
        y_max,
        y_desc: "distance (m)",
        level: (r_col, format!("r_col = {r_col} m"), BLACK.stroke_width(2)),
        legend_at: None,
    };
    time_chart(path, axes, |chart| {
        for (i, a) in agents.iter().enumerate() {
            let task_colour = arr(a, "samples")?
                .last()
                .and_then(|s| s["task"].as_u64())
                .map_or(VOID, |j| palette(j as usize));
            let pts: Vec<(f64, f64)> = series
                .iter()
                .filter_map(|s| Some((s["t"].as_f64()?, s["nearest"].get(i)?.as_f64()?.min(y_max))))
                .collect();
            chart
                .draw_series(LineSeries::new(pts, task_colour.mix(0.6)))
                .map_err(err)?;
        }
        Ok(())
    })
}

fn rsi(r: &Value, path: &Path) -> Result<(), String> {
    let series = arr(r, "series")?;
    let tasks = arr(r, "tasks")?;
    let t_f = f(r, "t_f")?;
    let mut y_max: f64 = 1.5;
    for s in series {
        for v in arr(s, "rsi")?.iter().filter_map(Value::as_f64) {
            y_max = y_max.max(v * 1.1);
        }
    }
    let axes = Axes {
        caption: "Achieved RSI per task (J/S over burn-through)",
        t_f,
        y_max,
        y_desc: "RSI",
        level: (1.0, "requirement (RSI = 1)".into(), BLACK.into()),
        legend_at: Some(SeriesLabelPosition::UpperLeft),
    };
    time_chart(path, axes, |chart| {
        for (j, tk) in tasks.iter().enumerate() {
            let pts: Vec<(f64, f64)> = series
                .iter()
                .filter_map(|s| Some((s["t"].as_f64()?, s["rsi"].get(j)?.as_f64()?)))
                .collect();
            let c = palette(j);
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(err)?
                .label(tk["name"].as_str().unwrap_or("task").to_string())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        Ok(())
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn summary(r: &Value, timings: Option<&Value>, figures: &[String]) -> Result<String, String> {
    let o = r.get("outcome").ok_or("results: field `outcome` missing")?;
    let c = o
        .get("check")
        .ok_or("results: field `outcome.check` missing")?;
    let mut s = String::new();
    let name = r["scenario"].as_str().unwrap_or("?");
    let _ = writeln!(s, "# Mission `{name}`\n");
    let _ = writeln!(
        s,
        "Seed {}, mission id {}, t_f = {} s, replanning every {} s.\n",
        r["seed"],
        r["mission_id"].as_str().unwrap_or("?"),
        f(r, "t_f")?,
        f(r, "replan_every")?
    );
    let _ = writeln!(s, "## Outcome\n");
    let rsi: Vec<String> = arr(o, "rsi")?
        .iter()
        .map(|x| format!("{:.4}", x.as_f64().unwrap_or(f64::NAN)))
        .collect();
    let rows = [
        ("RSI of each task at t_f".to_string(), rsi.join(", ")),
        (
            "J_A (smallest RSI at t_f)".into(),
            format!("{:.4}", f(o, "j_a")?),
        ),
        (
            "J*_LHR of the dummy problem (Prop. 6), survivors' start states".into(),
            format!("{:.4}", f(o, "dummy_lhr_survivors")?),
        ),
        (
            "lower bound J_A / J*_LHR (paper: 0.9742)".into(),
            format!("{:.4}", f(o, "bound")?),
        ),
        (
            "every task satisfied (RSI ≥ 1)".into(),
            o["every_task_satisfied"].to_string(),
        ),
        (
            "every survivor parked at rest on a distinct position".into(),
            o["all_parked"].to_string(),
        ),
        (
            "min distance between live agents (samples and segments)".into(),
            format!(
                "{:.3} m (r_col = {} m)",
                f(c, "min_separation")?,
                f(r, "r_col")?
            ),
        ),
        (
            "min clearance to an obstacle's edge".into(),
            format!("{:.3} m", f(c, "min_obstacle_clearance")?),
        ),
        (
            "max speed / max acceleration".into(),
            format!(
                "{:.4} m/s / {:.4} m/s² (limits {} / {})",
                f(c, "max_speed")?,
                f(c, "max_acceleration")?,
                f(r, "v_max")?,
                f(r, "u_max")?
            ),
        ),
        (
            format!("every constraint holds (tolerance {})", f(c, "tolerance")?),
            c["holds"].to_string(),
        ),
    ];
    let _ = writeln!(s, "| quantity | value |\n|---|---|");
    for (quantity, value) in rows {
        let _ = writeln!(s, "| {quantity} | {value} |");
    }
    let _ = writeln!(s);

    if let Some(tm) = timings {
        let _ = writeln!(s, "## Computation time (Table 4 style)\n");
        let _ = writeln!(
            s,
            "Measured in this run (wall clock varies between runs; results.json does not). \
             Per agent: median over agents and rounds of one agent's CPU time in a round. \
             Swarm: mean over rounds of the sum over agents (what one computer running every \
             agent in turn spends). Paper (MATLAB + CVX, 2014 Mac mini, per horizon): \
             coalition formation 0.101 s, position allocation 0.045 s, path planning 5.088 s.\n"
        );
        let _ = writeln!(
            s,
            "| stage | per agent, median (ms) | swarm per round, mean (ms) |\n|---|---|---|"
        );
        let rounds = arr(tm, "rounds")?;
        for (label, key, swarm_key) in [
            (
                "abstraction (costs, Alg. 4 line 4)",
                "costs_ms",
                "swarm_costs_ms",
            ),
            (
                "coalition formation (Alg. 1, 2, 5 + improvement)",
                "coalition_ms",
                "swarm_coalition_ms",
            ),
            (
                "position allocation (Sec. 5)",
                "position_ms",
                "swarm_position_ms",
            ),
            ("path planning (Alg. 3)", "planning_ms", "swarm_planning_ms"),
        ] {
            let per: Vec<f64> = rounds
                .iter()
                .flat_map(|rd| rd["agents"].as_array().into_iter().flatten())
                .filter_map(|a| a[key].as_f64())
                .collect();
            let sw: Vec<f64> = rounds
                .iter()
                .filter_map(|rd| rd[swarm_key].as_f64())
                .collect();
            let mean = sw.iter().sum::<f64>() / sw.len().max(1) as f64;
            let _ = writeln!(s, "| {label} | {:.3} | {:.1} |", median(per), mean);
        }
        let solves: Vec<f64> = rounds
            .iter()
            .flat_map(|rd| rd["agents"].as_array().into_iter().flatten())
            .filter_map(|a| a["solves"].as_f64())
            .collect();
        let _ = writeln!(
            s,
            "\nSOCP solves per agent per round: median {:.0}. Whole mission wall time in this process: {:.1} s.\n",
            median(solves),
            tm["mission_wall_ms"].as_f64().unwrap_or(f64::NAN) / 1e3
        );
    }

    let _ = writeln!(s, "## Rounds\n");
    let _ = writeln!(s, "| round | epoch | computed at (s) | window from (s) | live | partition adopted | min RSI | iterations | converged | solves | min separation of plans (m) |\n|---|---|---|---|---|---|---|---|---|---|---|");
    for rd in arr(r, "rounds")? {
        let p = &rd["planning"];
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.4} | {} | {} | {} | {:.2} |",
            rd["index"],
            rd["epoch"],
            rd["computed_at"],
            rd["window_start"],
            rd["members"].as_array().map_or(0, Vec::len),
            rd["adopted"],
            rd["min_rsi"].as_f64().unwrap_or(f64::NAN),
            p["iterations"],
            p["converged"],
            p["solves"],
            p["min_separation"].as_f64().unwrap_or(f64::NAN)
        );
    }
    let events = arr(r, "events")?;
    let _ = writeln!(s, "\n## Events ({})\n", events.len());
    for e in events {
        let _ = writeln!(
            s,
            "- t = {} s{}: {} — {}",
            e["t"],
            e["agent"]
                .as_u64()
                .map(|a| format!(", agent {a}"))
                .unwrap_or_default(),
            e["kind"].as_str().unwrap_or("?"),
            e["detail"].as_str().unwrap_or("")
        );
    }
    let _ = writeln!(s, "\n## Figures\n");
    for fig in figures {
        let _ = writeln!(s, "![{fig}]({fig})");
    }
    Ok(s)
}
