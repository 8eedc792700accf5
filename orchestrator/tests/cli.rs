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
