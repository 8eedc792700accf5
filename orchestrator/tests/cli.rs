//! The command line, run as a user would.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_orchestrator"))
}

/// Runs the binary and insists it succeeded.
fn run_ok(args: &[&str]) -> std::process::Output {
    let out = bin().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Numbers of a JSON array.
fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Every task's RSI of the partition under `key`, recomputed from the file alone (w_bar and
/// requirements).
fn rsi_from_file(v: &serde_json::Value, key: &str) -> Vec<f64> {
    let w = v["instance"]["w_bar"].as_array().unwrap();
    let req = floats(&v["instance"]["requirements"]);
    let mut sums = vec![0.0; req.len()];
    for (i, p) in v[key].as_array().unwrap().iter().enumerate() {
        if let Some(j) = p.as_u64() {
            sums[j as usize] += w[i][j as usize].as_f64().unwrap();
        }
    }
    sums.iter().zip(&req).map(|(s, r)| s / r).collect()
}

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

#[test]
fn allocate_json_is_complete_and_consistent() {
    let path = repo("scenarios/small-8.toml");
    let out = run_ok(&["allocate", "--json", path.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(v["schema"], "swarm-decide/allocation/v1");
    assert_eq!(v["instance"]["w_bar"].as_array().unwrap().len(), 8);
    assert_eq!(v["partition"].as_array().unwrap().len(), 8);
    let recomputed = rsi_from_file(&v, "partition");
    let rsi = floats(&v["rsi"]);
    for (j, (a, b)) in recomputed.iter().zip(&rsi).enumerate() {
        assert!((a - b).abs() < 1e-9, "task {j}");
        assert!(*b >= 1.0);
    }
    let min = v["min_rsi"].as_f64().unwrap();
    assert!(v["lhr_bound"].as_f64().unwrap() >= min);
    // Positions: every member placed on a distinct position of its task.
    let mut seen = std::collections::HashSet::new();
    for a in v["agents"].as_array().unwrap() {
        let key = (
            a["task"].as_u64().unwrap(),
            a["position_index"].as_u64().unwrap(),
        );
        assert!(seen.insert(key), "position {key:?} used twice");
    }
}

#[test]
fn allocate_prints_tables() {
    let path = repo("scenarios/small-4.toml");
    let out = run_ok(&["allocate", path.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Min RSI") && text.contains("radar-1") && text.contains("J_LHR"),
        "{text}"
    );
}

#[test]
fn a_bad_scenario_names_the_field() {
    let dir = std::env::temp_dir().join(format!("swarm-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(repo("scenarios/small-4.toml"))
        .unwrap()
        .replacen("radius = 60.0", "radius = -1.0", 1);
    std::fs::write(&bad, text).unwrap();
    let out = bin().arg("allocate").arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("obstacles[0].radius") && err.contains("positive"),
        "{err}"
    );
    let out = bin()
        .arg("check")
        .arg(dir.join("missing.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn generate_writes_a_valid_scenario() {
    let out = run_ok(&[
        "generate",
        "--agents",
        "20",
        "--tasks",
        "3",
        "--obstacles",
        "2",
        "--seed",
        "4",
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    let s = agent::mission::Scenario::from_toml(&text, "generated").expect("valid");
    assert_eq!(s.agents.len(), 20);
    let out = bin()
        .args(["generate", "--agents", "2", "--tasks", "3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn help_explains() {
    let out = bin().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["allocate", "generate", "check", "bench", "RUST_LOG"] {
        assert!(text.contains(cmd), "--help lacks {cmd}:\n{text}");
    }
}

#[test]
fn exact_optimum_bounds_the_answer_and_matches_its_partition() {
    let path = repo("scenarios/small-8.toml");
    let out = run_ok(&["allocate", "--json", "--exact", path.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let opt = v["exact_optimum"].as_f64().unwrap();
    assert!(opt >= v["min_rsi"].as_f64().unwrap() - 1e-12);
    assert!(opt <= v["lhr_bound"].as_f64().unwrap() + 1e-12);
    // The optimum is the minimum RSI of the partition given with it.
    let min = rsi_from_file(&v, "exact_partition")
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    assert!((min - opt).abs() < 1e-9, "{min} vs {opt}");
}

/// A fresh, empty directory under the target dir for one test.
fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn sim_writes_results_figures_and_summary() {
    let dir = scratch("sim-small-8");
    let out = run_ok(&[
        "sim",
        repo("scenarios/small-8.toml").to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("J_A"), "{stdout}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(r["schema"], "swarm-decide/results/v1");
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("timings.json")).unwrap()).unwrap();
    assert_eq!(t["schema"], "swarm-decide/timings/v1");
    // The final RSIs recomputed from the file alone: k_a·G/d² of each task's survivors at
    // their last sample over R_j, with G = d_min²·w_i0/k_a taken from the samples.
    let tasks = r["tasks"].as_array().unwrap();
    let mut sums = vec![0.0; tasks.len()];
    for a in r["agents"].as_array().unwrap() {
        if !a["failed_at"].is_null() {
            continue;
        }
        let last = a["samples"].as_array().unwrap().last().unwrap();
        if let Some(j) = last["task"].as_u64() {
            let c = floats(&tasks[j as usize]["center"]);
            let p = floats(&last["p"]);
            let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
            let d_min = tasks[j as usize]["d_min"].as_f64().unwrap();
            let jam = last["resource"].as_f64().unwrap() * d_min * d_min / d2.max(d_min * d_min);
            sums[j as usize] += jam / tasks[j as usize]["requirement"].as_f64().unwrap();
        }
    }
    let rsi = floats(&r["outcome"]["rsi"]);
    for (a, b) in sums.iter().zip(&rsi) {
        assert!((a - b).abs() <= 1e-9 * b.abs(), "{sums:?} vs {rsi:?}");
    }
    let last = format!(
        "snapshot-t{:03}.svg",
        r["t_f"].as_f64().unwrap().round() as i64
    );
    for f in [
        "summary.md",
        "separation.svg",
        "rsi.svg",
        "snapshot-t000.svg",
        &last,
    ] {
        let text = std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(!text.is_empty(), "{f} is empty");
    }
    // `report` redraws from the files alone.
    std::fs::remove_file(dir.join("rsi.svg")).unwrap();
    std::fs::remove_file(dir.join("summary.md")).unwrap();
    run_ok(&["report", dir.to_str().unwrap()]);
    assert!(dir.join("rsi.svg").exists() && dir.join("summary.md").exists());
}

#[test]
fn sim_and_report_fail_clearly_on_bad_input() {
    let out = bin().args(["sim", "no/such/file.toml"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no/such/file.toml"));
    let dir = scratch("report-empty");
    let out = bin()
        .args(["report", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("results.json"));
}

/// Scenarios beyond the bounds, or beyond the memory budget, are refused by `check`, `sim`
/// and `run` before anything is allocated for them, naming the field and the reason.
#[test]
fn oversized_scenarios_are_refused_before_allocating() {
    let dir = scratch("oversized");
    let paper = std::fs::read_to_string(repo("scenarios/jamming-50.toml")).unwrap();
    let endless = dir.join("endless.toml");
    std::fs::write(&endless, paper.replacen("t_f = 180.0", "t_f = 1e12", 1)).unwrap();
    let nan = dir.join("nan.toml");
    std::fs::write(
        &nan,
        paper.replacen("direction_deg = 180.0", "direction_deg = nan", 1),
    )
    .unwrap();
    for (file, field) in [
        (&endless, "horizon.t_f"),
        (&nan, "tasks[0].main_lobe.direction_deg"),
    ] {
        for cmd in ["check", "sim", "run"] {
            let mut c = bin();
            c.arg(cmd).arg(file);
            if cmd != "check" {
                c.args(["--out", dir.join("out").to_str().unwrap()]);
            }
            if cmd == "run" {
                // Refused before the router starts: no port is opened, no agent waited for.
                c.args(["--timeout", "1", "--listen", "tcp/127.0.0.1:1"]);
            }
            let out = c.output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{cmd} {}", file.display());
            assert!(err.contains(field), "{cmd}: {err}");
        }
    }
    // A valid mission over the memory limit: refused with the estimate and the flag.
    let out = bin()
        .args(["sim", repo("scenarios/jamming-50.toml").to_str().unwrap()])
        .args([
            "--memory-limit-gib",
            "0.001",
            "--out",
            dir.join("out").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--memory-limit-gib") && err.contains("GiB"),
        "{err}"
    );
    assert!(!dir.join("out").join("results.json").exists());
    let out = run_ok(&["check", repo("scenarios/jamming-50.toml").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("GiB of memory"));
}

/// Killing every agent is refused at the command line, before anything starts.
#[test]
fn kill_random_of_every_agent_is_refused() {
    let scenario = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/small-4.toml");
    let out = bin()
        .args(["run", scenario.to_str().unwrap(), "--kill-random", "4@10"])
        .args(["--listen", "tcp/127.0.0.1:1", "--timeout", "1"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("would kill every agent"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// `collect` given what is not a mission's flight records says which file and why, and
/// panics on none of it.
#[test]
fn collect_refuses_what_is_not_a_flight_record() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("collect-bad");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let fail = |args: &[&str]| -> String {
        let out = bin().args(args).output().unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!err.contains("panicked"), "{err}");
        err
    };
    let d = dir.to_str().unwrap();
    assert!(fail(&["collect", d]).contains("holds no flight record"));
    let garbage = dir.join("agent-0.json");
    std::fs::write(&garbage, "{\"schema\": 1, \"agent\": 0}").unwrap();
    let err = fail(&["collect", d]);
    assert!(
        err.contains("agent-0.json") && err.contains("not a flight record"),
        "{err}"
    );
    // A record whose mission id is not that of the mission it holds.
    let scenario = std::fs::read_to_string(repo("scenarios/small-4.toml")).unwrap();
    let mut record = serde_json::json!({
        "schema": protocol::control::FLIGHT_RECORD_SCHEMA,
        "agent": 0,
        "mission": "0000000000000000",
        "scenario": scenario,
        "reports": [],
    });
    std::fs::write(&garbage, record.to_string()).unwrap();
    let err = fail(&["collect", d]);
    assert!(err.contains("is not that of the mission it holds"), "{err}");
    // A record of another schema.
    record["schema"] = serde_json::json!(1);
    std::fs::write(&garbage, record.to_string()).unwrap();
    let err = fail(&["collect", d]);
    assert!(
        err.contains("flight record schema 1, this orchestrator reads"),
        "{err}"
    );
}
