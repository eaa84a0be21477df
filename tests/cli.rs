//! End-to-end tests of the `peerrl` binary: training, evaluation, datasets, plots and the
//! messages bad input gets. Networks are small and runs short; these check the plumbing, the
//! long runs that measure learning write to docs/results.md.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn peerrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_peerrl"))
        .args(args)
        .output()
        .expect("the peerrl binary runs")
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn assert_success(output: &Output) {
    assert!(
        output.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        output.status,
        stdout(output),
        stderr(output)
    );
}

/// Fails, showing the whole stream, unless `output`'s stdout holds `needle`.
fn assert_stdout_has(output: &Output, needle: &str) {
    let text = stdout(output);
    assert!(text.contains(needle), "{needle:?} not in stdout:\n{text}");
}

/// Fails, showing the whole stream, unless `output`'s stderr holds `needle`.
fn assert_stderr_has(output: &Output, needle: &str) {
    let text = stderr(output);
    assert!(text.contains(needle), "{needle:?} not in stderr:\n{text}");
}

fn assert_fails_with(output: &Output, message: &str) {
    assert!(
        !output.status.success(),
        "expected failure, got success:\n{}",
        stdout(output)
    );
    assert_eq!(
        output.status.code(),
        Some(1),
        "a clean error exit, not a panic"
    );
    let err = stderr(output);
    assert!(err.contains(message), "stderr lacks `{message}`:\n{err}");
    assert!(!err.contains("panicked"), "panicked:\n{err}");
}

/// Small networks and few steps: what the end-to-end tests train with.
const SMALL: &[&str] = &[
    "--set",
    "td3.hidden=[32, 32]",
    "--set",
    "batch_size=64",
    "--set",
    "eval_every=200",
    "--set",
    "log_every=100",
    "--set",
    "eval_episodes=2",
    "--quiet",
];

fn train_small(algo: &str, dataset: &str, out: &Path, steps: u32) -> Output {
    train_small_with(algo, dataset, out, steps, &[])
}

/// [`train_small`] with `extra` arguments after the small settings.
fn train_small_with(algo: &str, dataset: &str, out: &Path, steps: u32, extra: &[&str]) -> Output {
    let steps = steps.to_string();
    let out = out.to_string_lossy().into_owned();
    let mut args = vec![
        "train",
        "--algo",
        algo,
        "--dataset",
        dataset,
        "--steps",
        &steps,
        "--out",
        &out,
    ];
    args.extend_from_slice(SMALL);
    args.extend_from_slice(extra);
    peerrl(&args)
}

fn summary(run: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(run.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

#[test]
fn td3_bc_and_pic_td3_train_on_lineworld_medium_and_hard() {
    let dir = tempfile::tempdir().expect("tempdir");
    for dataset in ["lineworld-medium", "lineworld-hard"] {
        for algo in ["td3-bc", "pic-td3"] {
            let run = dir.path().join(format!("{algo}-{dataset}"));
            let output = train_small(algo, dataset, &run, 600);
            assert_success(&output);
            assert_stdout_has(&output, "final evaluation");

            let summary = summary(&run);
            assert_eq!(summary["algo"], algo);
            assert_eq!(summary["steps"], 600);
            let eval = &summary["final_eval"];
            let success = eval["success_rate"].as_f64().expect("success rate");
            assert!((0.0..=1.0).contains(&success));
            assert_eq!(summary["peer_index_seconds"].is_null(), algo == "td3-bc");

            let train_csv = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
            let header = train_csv.lines().next().expect("header");
            assert!(
                header.starts_with("step,steps_per_second,critic_loss"),
                "{header}"
            );
            let constraint = if algo == "td3-bc" {
                "bc_loss"
            } else {
                "pic_loss"
            };
            assert!(header.contains(constraint), "{header}");
            assert_eq!(train_csv.lines().count(), 1 + 6, "one row per 100 steps");
            let eval_csv = std::fs::read_to_string(run.join("eval.csv")).expect("eval.csv");
            assert_eq!(
                eval_csv.lines().count(),
                1 + 3,
                "evaluations at 200, 400, 600"
            );
        }
    }
}

#[test]
fn eval_of_the_checkpoint_reproduces_the_final_evaluation() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    assert_success(&train_small("pic-td3", "lineworld-hard", &run, 300));
    let trained = summary(&run)["final_eval"]["mean_return"]
        .as_f64()
        .expect("return");

    let inspect = peerrl(&["inspect", run.to_str().expect("utf-8")]);
    assert_success(&inspect);
    assert_eq!(
        stdout(&inspect).lines().count(),
        2 + 100,
        "one line per lineworld cell"
    );

    let output = peerrl(&["eval", run.to_str().expect("utf-8"), "--episodes", "2"]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("at step 300"), "{text}");
    assert!(
        text.contains(&format!("return {trained:.2}")),
        "lineworld is deterministic, so the reloaded policy must score {trained:.2}: {text}"
    );
}

#[test]
fn export_writes_onnx_and_torch_files_and_names_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("td3-bc");
    assert_success(&train_small("td3-bc", "lineworld-medium", &run, 200));
    let run_arg = run.to_str().unwrap();
    let onnx = dir.path().join("exports/policy.onnx");
    let output = peerrl(&[
        "export",
        run_arg,
        "--format",
        "onnx",
        "--out",
        onnx.to_str().unwrap(),
    ]);
    assert_success(&output);
    assert_stdout_has(&output, "td3-bc at step 200 (");
    assert_stdout_has(
        &output,
        "Sequential(Linear(1, 32), ReLU(), Linear(32, 32), ReLU(), Linear(32, 1), Tanh())",
    );
    assert_stdout_has(&output, &format!("wrote {} (onnx)", onnx.display()));
    let model = std::fs::read(&onnx).expect("the model is written");
    // ModelProto field 1, ir_version 8.
    assert_eq!(&model[..2], &[0x08, 0x08]);

    let torch = dir.path().join("policy.safetensors");
    let output = peerrl(&[
        "export",
        run_arg,
        "--format",
        "torch",
        "--out",
        torch.to_str().unwrap(),
    ]);
    assert_success(&output);
    let file = std::fs::read(&torch).expect("the tensors are written");
    let header_len = u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value =
        serde_json::from_slice(&file[8..8 + header_len]).expect("a JSON header");
    assert_eq!(header["net.0.weight"]["shape"], serde_json::json!([32, 1]));
    assert_eq!(header["net.4.bias"]["shape"], serde_json::json!([1]));
    assert_eq!(header["__metadata__"]["algorithm"], "td3-bc");

    let unknown = peerrl(&["export", run_arg, "--format", "tflite", "--out", "x"]);
    assert_eq!(unknown.status.code(), Some(2), "a usage error");
    assert_stderr_has(
        &unknown,
        "unknown export format `tflite`; known: onnx, torch",
    );
    assert_fails_with(
        &peerrl(&[
            "export",
            "/no/such/run",
            "--format",
            "onnx",
            "--out",
            "x.onnx",
        ]),
        "/no/such/run",
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert_fails_with(
        &peerrl(&[
            "export",
            empty.to_str().unwrap(),
            "--format",
            "torch",
            "--out",
            "x.safetensors",
        ]),
        "no checkpoint (step_*.json) in this directory",
    );
    assert!(!Path::new("x.safetensors").exists() && !Path::new("x.onnx").exists());
}

/// Trains `algo` for 300 steps on lineworld-hard with tiny networks, then reloads the run with
/// `eval` and `inspect`; returns the run's train.csv header.
fn train_and_reload(algo: &str, dir: &Path) -> String {
    let run = dir.join(algo);
    let hidden = format!("{algo}.hidden=[16, 16]");
    let mut args = vec![
        "train",
        "--algo",
        algo,
        "--dataset",
        "lineworld-hard",
        "--steps",
        "300",
        "--out",
        run.to_str().expect("utf-8"),
        "--set",
        &hidden,
    ];
    args.extend_from_slice(&SMALL[2..]);
    assert_success(&peerrl(&args));
    let summary = summary(&run);
    assert_eq!(summary["algo"], algo);
    let trained = summary["final_eval"]["mean_return"]
        .as_f64()
        .expect("return");

    let output = peerrl(&["eval", run.to_str().expect("utf-8"), "--episodes", "2"]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("at step 300"), "{text}");
    assert!(text.contains(&format!("return {trained:.2}")), "{text}");
    let inspect = peerrl(&["inspect", run.to_str().expect("utf-8")]);
    assert_success(&inspect);
    assert_eq!(stdout(&inspect).lines().count(), 2 + 100);

    let train_csv = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
    train_csv.lines().next().expect("header").to_string()
}

#[test]
fn bc_trains_on_lineworld_and_reloads_for_eval() {
    let dir = tempfile::tempdir().expect("tempdir");
    let header = train_and_reload("bc", dir.path());
    assert!(header.contains("bc_loss"), "{header}");
    assert!(
        !header.contains("critic_loss"),
        "BC has no critic: {header}"
    );
}

#[test]
fn prdc_trains_on_lineworld_and_reloads_for_eval() {
    let dir = tempfile::tempdir().expect("tempdir");
    let header = train_and_reload("prdc", dir.path());
    for column in ["critic_loss", "dc_loss", "nn_distance"] {
        assert!(header.contains(column), "{header}");
    }
}

#[test]
fn dataset_file_round_trips_through_make_and_train() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("lineworld-random.hdf5");
    let file_arg = file.to_str().expect("utf-8");
    let output = peerrl(&["datasets", "make", "lineworld-random", "--out", file_arg]);
    assert_success(&output);
    assert_stdout_has(&output, "wrote 9900 transitions");

    let info = peerrl(&["datasets", "info", file_arg]);
    assert_success(&info);
    let text = stdout(&info);
    for line in ["format: D4RL", "env: lineworld", "transitions: 9900"] {
        assert!(text.contains(line), "no `{line}` in {text}");
    }

    let info_json = |spec: &str| -> serde_json::Value {
        let info = peerrl(&["datasets", "info", spec, "--json"]);
        assert_success(&info);
        serde_json::from_str(&stdout(&info)).expect("JSON")
    };
    let json = info_json(file_arg);
    assert_eq!(json["format"], "d4rl");
    assert_eq!(json["env"], "lineworld");
    assert_eq!(json["stats"]["transitions"], 9900);
    let episodes = json["stats"]["episodes"].as_u64().expect("episodes");
    assert!(episodes > 0, "{json}");
    assert_eq!(
        json["metadata"]["source"],
        "peerrl datasets make lineworld-random --seed 0"
    );
    let digest = json["content_sha256"].as_str().expect("content_sha256");
    assert_eq!(digest.len(), 64, "{json}");
    assert!(
        text.contains(&format!("content sha256: {digest}")),
        "{text}"
    );
    let content_sha256 = |spec: &str| {
        info_json(spec)["content_sha256"]
            .as_str()
            .expect("content_sha256")
            .to_string()
    };
    assert_eq!(
        content_sha256("lineworld-random"),
        digest,
        "the file and the built-in dataset it was written from differ"
    );
    assert_ne!(content_sha256("lineworld-medium"), digest);

    let run = dir.path().join("from-file");
    let output = train_small("pic-td3", file_arg, &run, 200);
    assert_success(&output);
    assert_eq!(
        summary(&run)["env"],
        "lineworld",
        "the file's metadata names its env"
    );
}

#[test]
fn plot_writes_lineworld_and_gridworld_pictures() {
    let dir = tempfile::tempdir().expect("tempdir");
    let lineworld = dir.path().join("lineworld");
    let gridworld = dir.path().join("gridworld");
    assert_success(&train_small("td3-bc", "lineworld-easy", &lineworld, 200));
    assert_success(&train_small("pic-td3", "gridworld", &gridworld, 200));
    let compare = dir.path().join("compare.png");
    let output = peerrl(&[
        "plot",
        lineworld.to_str().expect("utf-8"),
        "--compare",
        compare.to_str().expect("utf-8"),
    ]);
    assert_success(&output);
    let output = peerrl(&["plot", gridworld.to_str().expect("utf-8")]);
    assert_success(&output);
    let pictures: Vec<PathBuf> = vec![
        lineworld.join("plots/lineworld_policy.png"),
        lineworld.join("plots/eval_return.png"),
        gridworld.join("plots/gridworld.png"),
        gridworld.join("plots/q_vs_returns.png"),
        gridworld.join("plots/peer_share.png"),
        gridworld.join("plots/a_star_movement.png"),
        lineworld.join("plots/q_vs_returns.png"),
        compare,
    ];
    for without_pic in ["peer_share.png", "a_star_movement.png"] {
        assert!(!lineworld.join("plots").join(without_pic).exists());
    }
    for picture in pictures {
        let bytes =
            std::fs::read(&picture).unwrap_or_else(|_| panic!("{} exists", picture.display()));
        assert_eq!(
            &bytes[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} is a PNG",
            picture.display()
        );
    }
}

#[test]
fn train_without_a_dataset_uses_the_embedded_lineworld_hard_preset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("default");
    let output = peerrl(&[
        "train",
        "--steps",
        "50",
        "--set",
        "td3.hidden=[16]",
        "--quiet",
        "--out",
        run.to_str().expect("utf-8"),
    ]);
    assert_success(&output);
    let summary = summary(&run);
    assert_eq!(summary["algo"], "pic-td3");
    assert_eq!(summary["dataset"], "lineworld-hard");
}

#[test]
fn bench_reports_every_algorithm() {
    let output = peerrl(&[
        "bench",
        "--transitions",
        "5000",
        "--steps",
        "5",
        "--warmup",
        "1",
        "--set",
        "td3.hidden=[32, 32]",
        "--env",
        "lineworld",
        "--env-steps",
        "500",
    ]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(
        ["td3-bc", "pic-td3", "bc", "prdc"]
            .iter()
            .all(|algo| text.contains(&format!("| {algo} |"))),
        "{text}"
    );
    assert!(text.contains("peer index build"), "{text}");
    assert!(
        text.lines()
            .any(|line| line.starts_with("CPU: ") && line.ends_with(" threads")),
        "the benchmark names its CPU: {text}"
    );
    assert!(
        text.contains("| environment | steps/s |\n|---|---:|\n| lineworld | "),
        "{text}"
    );
}

/// `bench --profile` splits each step into its phases: shares adding up to the whole step, and
/// the critics' phase of TD3+BC doing exactly the arithmetic of two critics' forward and
/// backward passes.
#[test]
fn bench_profile_splits_each_step_into_phases() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let output = peerrl(&[
        "bench",
        "--transitions",
        "5000",
        "--steps",
        "6",
        "--warmup",
        "1",
        "--algo",
        "td3-bc",
        "--algo",
        "iql",
        "--algo",
        "edac",
        "--set",
        "sac_n.hidden=[32, 32]",
        "--set",
        "sac_n.num_critics=3",
        "--profile",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_success(&output);
    assert!(stdout(&output).contains("| phase | ms/step | share | GFLOP/s |"));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(
        report["cpu"].as_str().is_some_and(|cpu| !cpu.is_empty()),
        "{report}"
    );
    for row in report["rows"].as_array().unwrap() {
        let phases = row["profile"]["phases"].as_array().unwrap();
        let name = |p: &serde_json::Value| p["name"].as_str().unwrap().to_string();
        let names: Vec<String> = phases.iter().map(name).collect();
        // IQL's value update runs beside its critics, so they share one phase.
        let critics = if row["algo"] == "iql" {
            "value and critics"
        } else {
            "critics"
        };
        for wanted in ["sampling", "target", critics, "actor", "Adam", "other"] {
            assert!(
                names.iter().any(|n| n == wanted),
                "{}: {names:?}",
                row["algo"]
            );
        }
        let shares: f64 = phases.iter().map(|p| p["share"].as_f64().unwrap()).sum();
        assert!(
            (shares - 1.0).abs() < 1e-6,
            "{}: shares {shares}",
            row["algo"]
        );
    }
    let td3 = &report["rows"][0];
    assert_eq!(td3["algo"], "td3-bc");
    let critics = td3["profile"]["phases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "critics")
        .unwrap();
    // Per critic and row: forward and weight gradient 23·256 + 256·256 + 256 multiply-adds
    // each, hidden-layer input gradients 256·256 + 256; two critics, 256 rows, 2 FLOP each.
    let expected = 2.0 * 2.0 * 256.0 * (2.0 * (23.0 * 256.0 + 65536.0 + 256.0) + 65792.0) / 1e9;
    let measured = critics["gflop_per_step"].as_f64().unwrap();
    assert!(
        (measured - expected).abs() < 0.01 * expected,
        "critics {measured} GFLOP per step, expected {expected}"
    );
}

/// Every file of a run directory and its bytes, to check that a command left the run alone.
fn run_files(run: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut folders = vec![run.to_path_buf()];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(&folder).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                folders.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                files.push((path, bytes));
            }
        }
    }
    files.sort();
    files
}

/// `bench --run` times a run's own algorithm on its own dataset from its newest checkpoint, or
/// from the one named, and leaves the run as it was.
#[test]
fn bench_times_a_run_from_its_checkpoint_and_leaves_it_alone() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("pic");
    let trained = train_small_with(
        "pic-td3",
        "lineworld-medium",
        &run,
        200,
        &["--set", "checkpoint_every=100"],
    );
    assert_success(&trained);
    let before = run_files(&run);
    let json = dir.path().join("bench.json");
    let older = run.join("checkpoints/step_000000100.json");
    let output = peerrl(&[
        "bench",
        "--run",
        run.to_str().unwrap(),
        "--run",
        older.to_str().unwrap(),
        "--steps",
        "3",
        "--warmup",
        "1",
        "--profile",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_success(&output);
    assert_eq!(run_files(&run), before, "bench changed the run directory");
    let text = stdout(&output);
    assert!(!text.contains("synthetic dataset"), "{text}");
    assert!(text.contains("| pic-td3 | "), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = report["rows"].as_array().unwrap();
    let steps: Vec<u64> = rows
        .iter()
        .map(|row| row["checkpoint"]["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [200, 100]);
    for row in rows {
        assert_eq!(row["algo"], "pic-td3");
        assert_eq!(row["checkpoint"]["dataset"], "lineworld-medium");
        assert_eq!(row["networks"], "32-32, 2 critics");
        let phases = row["profile"]["phases"].as_array().unwrap();
        assert!(
            phases
                .iter()
                .any(|p| p["name"].as_str().unwrap().contains("a* selection")),
            "{phases:?}"
        );
    }

    let missing = dir.path().join("no-such-run");
    assert_fails_with(
        &peerrl(&["bench", "--run", missing.to_str().unwrap()]),
        "no-such-run",
    );
    assert_fails_with(
        &peerrl(&["bench", "--peer-cache", dir.path().to_str().unwrap()]),
        "--peer-cache needs --run or --dataset",
    );
    let online = dir.path().join("online");
    assert_success(&online_small(&online, 300, &[]));
    assert_fails_with(
        &peerrl(&["bench", "--run", online.to_str().unwrap()]),
        "an online run's checkpoint",
    );
}

/// `bench --dataset` times the algorithms on a real dataset instead of the synthetic one.
#[test]
fn bench_times_the_algorithms_on_a_dataset_given() {
    let output = peerrl(&[
        "bench",
        "--dataset",
        "gridworld",
        "--algo",
        "td3-bc",
        "--algo",
        "pic-td3",
        "--steps",
        "3",
        "--warmup",
        "1",
        "--set",
        "td3.hidden=[32, 32]",
    ]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("dataset gridworld: "), "{text}");
    assert!(text.contains(", obs 2, act 2; "), "{text}");
    assert!(!text.contains("synthetic"), "{text}");
    assert!(text.contains("| pic-td3 | 32-32, 2 critics |"), "{text}");
    assert!(text.contains("peer index build"), "{text}");

    // A preset's settings, its algorithm without --algo, and --set above them.
    let preset_file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../presets/baselines/edac/hopper-medium.toml");
    let preset = peerrl(&[
        "bench",
        "--dataset",
        "gridworld",
        "--preset",
        preset_file.to_str().unwrap(),
        "--set",
        "sac_n.hidden=[16, 16]",
        "--steps",
        "2",
        "--warmup",
        "0",
    ]);
    assert_success(&preset);
    let text = stdout(&preset);
    assert!(text.contains("| edac | 16-16, 50 critics |"), "{text}");
    assert_eq!(text.matches("| 16-16, ").count(), 1, "{text}");

    let both = peerrl(&["bench", "--dataset", "gridworld", "--transitions", "10"]);
    assert_eq!(both.status.code(), Some(2), "a usage error");
    assert_fails_with(
        &peerrl(&["bench", "--dataset", "no-such-file.hdf5", "--algo", "bc"]),
        "no-such-file.hdf5",
    );
}

#[test]
fn unknown_algorithm_is_a_clear_error() {
    let output = peerrl(&[
        "train",
        "--algo",
        "td4",
        "--dataset",
        "lineworld-hard",
        "--quiet",
    ]);
    assert_fails_with(&output, "unknown algorithm `td4`");
}

#[test]
fn missing_dataset_file_is_a_clear_error() {
    let output = peerrl(&["train", "--dataset", "/nonexistent/data.hdf5", "--quiet"]);
    assert_fails_with(&output, "/nonexistent/data.hdf5");
}

#[test]
fn unknown_setting_is_a_clear_error() {
    let output = peerrl(&[
        "train",
        "--dataset",
        "lineworld-hard",
        "--set",
        "td3.detla=1",
        "--quiet",
    ]);
    assert_fails_with(&output, "td3.detla");
}

#[test]
fn k_not_below_the_number_of_distinct_states_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("run");
    let output = peerrl(&[
        "train",
        "--dataset",
        "lineworld-medium",
        "--set",
        "pic.k=99",
        "--quiet",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert_fails_with(&output, "pic.k = 99 needs at least 100 distinct states");
}

/// Trains `algo` (IQL or PIC-IQL) briefly on lineworld-hard with tiny networks, then reloads
/// the run with `peerrl eval`, which must reproduce the final evaluation.
fn iql_trains_and_evaluates_on_lineworld(algo: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join(algo);
    let out = run.to_string_lossy().into_owned();
    let mut args = vec![
        "train",
        "--algo",
        algo,
        "--dataset",
        "lineworld-hard",
        "--steps",
        "300",
        "--out",
        &out,
        "--set",
        "iql.hidden=[16, 16]",
    ];
    args.extend_from_slice(SMALL);
    assert_success(&peerrl(&args));
    let summary = summary(&run);
    assert_eq!(summary["algo"], algo);
    assert_eq!(summary["steps"], 300);
    assert_eq!(summary["peer_index_seconds"].is_null(), algo == "iql");
    let header = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
    let header = header.lines().next().expect("header");
    assert!(
        header.starts_with("step,steps_per_second,value_loss"),
        "{header}"
    );
    assert!(
        header.contains("q_loss") && header.contains("log_std"),
        "{header}"
    );
    assert_eq!(header.contains("pic_loss"), algo == "pic-iql", "{header}");
    let config = std::fs::read_to_string(run.join("config.toml")).expect("config.toml");
    assert!(
        config.contains("[iql]") && config.contains("hidden = [\n    16,"),
        "{config}"
    );

    let trained = summary["final_eval"]["mean_return"]
        .as_f64()
        .expect("return");
    let output = peerrl(&["eval", run.to_str().expect("utf-8"), "--episodes", "2"]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("at step 300"), "{text}");
    assert!(
        text.contains(&format!("return {trained:.2}")),
        "lineworld is deterministic, so the reloaded policy must score {trained:.2}: {text}"
    );
}

#[test]
fn iql_trains_on_lineworld_and_its_checkpoint_evaluates() {
    iql_trains_and_evaluates_on_lineworld("iql");
}

#[test]
fn pic_iql_trains_on_lineworld_and_its_checkpoint_evaluates() {
    iql_trains_and_evaluates_on_lineworld("pic-iql");
}

/// Tiny networks and short phases for online runs on lineworld.
const ONLINE_SMALL: &[&str] = &[
    "--set",
    "td3.hidden=[16, 16]",
    "--set",
    "batch_size=64",
    "--set",
    "warmup_steps=500",
    "--set",
    "eval_every=500",
    "--set",
    "eval_episodes=2",
    "--set",
    "log_every=250",
    "--quiet",
];

fn online_small(out: &Path, steps: u32, extra: &[&str]) -> Output {
    let steps = steps.to_string();
    let out = out.to_string_lossy().into_owned();
    let mut args = vec![
        "online",
        "--env",
        "lineworld",
        "--algo",
        "td3",
        "--steps",
        &steps,
        "--out",
        &out,
    ];
    args.extend_from_slice(ONLINE_SMALL);
    args.extend_from_slice(extra);
    peerrl(&args)
}

fn read_dataset(path: &Path) -> peerrl::data::Dataset {
    peerrl::data::read_d4rl(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every episode of a lineworld file ends with a flag, where the environment ends it: a
/// terminal on entering the goal (+100), a timeout at the 200-step limit, on the last row, or
/// on the rows in `cuts` (where a concatenated part ended). Returns the number of episodes.
fn assert_lineworld_episodes(dataset: &peerrl::data::Dataset, cuts: &[usize]) -> usize {
    let mut length = 0;
    let mut episodes = 0;
    let last = dataset.len() - 1;
    for i in 0..dataset.len() {
        length += 1;
        let (terminal, timeout) = (dataset.terminals()[i], dataset.timeouts()[i]);
        assert!(
            !(terminal && timeout),
            "row {i} is both terminal and timeout"
        );
        assert_eq!(terminal, dataset.rewards()[i] == 100.0, "row {i}");
        if timeout {
            assert!(
                length == 200 || i == last || cuts.contains(&i),
                "timeout after {length} steps at row {i}"
            );
        }
        assert!(
            length <= 200,
            "episode longer than the time limit at row {i}"
        );
        if terminal || timeout {
            episodes += 1;
            length = 0;
        }
    }
    assert!(
        dataset.terminals()[last] || dataset.timeouts()[last],
        "the last episode is closed"
    );
    episodes
}

#[test]
fn online_td3_writes_logs_checkpoints_at_steps_and_returns_and_its_replay() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("online");
    let output = online_small(
        &run,
        3000,
        &[
            "--set",
            "checkpoint_steps=[1500]",
            "--set",
            "checkpoint_returns=[0, 50, 1e9]",
            "--set",
            "save_replay=checkpoints",
        ],
    );
    assert_success(&output);
    for file in [
        "config.toml",
        "train.csv",
        "eval.csv",
        "metrics.jsonl",
        "summary.json",
        "replay.hdf5",
        "checkpoints/step_000001500.json",
        "checkpoints/step_000001500.replay.hdf5",
        "checkpoints/step_000003000.json",
        "checkpoints/return-0/step_000000500.json",
    ] {
        assert!(run.join(file).is_file(), "{file} missing");
    }
    let summary = summary(&run);
    assert_eq!(summary["steps"], 3000);
    assert_eq!(
        summary["updates"], 2500,
        "no updates during the 500 warm-up steps"
    );

    // A threshold's checkpoint exists exactly when, and where, an evaluation first reached it.
    let eval = std::fs::read_to_string(run.join("eval.csv")).expect("eval.csv");
    let evals: Vec<(u64, f64)> = eval
        .lines()
        .skip(1)
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            (cells[0].parse().unwrap(), cells[1].parse().unwrap())
        })
        .collect();
    assert_eq!(evals.len(), 6);
    let reached = summary["return_checkpoints"].as_array().expect("a list");
    for threshold in [0.0, 50.0, 1e9] {
        let dir = run.join(format!("checkpoints/return-{threshold}"));
        let first = evals.iter().find(|(_, r)| *r >= threshold);
        match first {
            Some((step, _)) => {
                assert!(
                    dir.join(format!("step_{step:09}.json")).is_file(),
                    "{threshold}"
                );
                assert!(
                    reached
                        .iter()
                        .any(|r| r["threshold"] == threshold && r["step"] == *step)
                );
            }
            None => assert!(!dir.exists(), "return-{threshold} was never reached"),
        }
    }
    assert!(reached.iter().all(|r| r["threshold"] != 1e9));

    let output = peerrl(&[
        "eval",
        run.join("checkpoints/return-0").to_str().expect("utf-8"),
        "--episodes",
        "2",
    ]);
    assert_success(&output);
    assert_stdout_has(&output, "td3 at step 500");

    let replay = read_dataset(&run.join("replay.hdf5"));
    assert_eq!(replay.len(), 3000, "every environment step");
    assert_lineworld_episodes(&replay, &[]);
    let at_checkpoint = read_dataset(&run.join("checkpoints/step_000001500.replay.hdf5"));
    assert_eq!(at_checkpoint.len(), 1500);
    assert_eq!(
        at_checkpoint.observations(),
        &replay.observations()[..1500],
        "the buffer until the checkpoint"
    );
}

#[test]
fn collect_makes_every_kind_of_lineworld_dataset() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("online");
    assert_success(&online_small(
        &run,
        1000,
        &[
            "--set",
            "checkpoint_returns=[0]",
            "--set",
            "save_replay=checkpoints",
        ],
    ));
    let file = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let medium_policy = run
        .join("checkpoints/return-0")
        .to_string_lossy()
        .into_owned();
    let run_dir = run.to_string_lossy().into_owned();
    let medium_replay = run
        .join("checkpoints/return-0/step_000000500.replay.hdf5")
        .to_string_lossy()
        .into_owned();
    let full_replay = run.join("replay.hdf5").to_string_lossy().into_owned();
    let collect = |args: &[&str]| {
        let mut all = vec!["datasets", "collect", "--env", "lineworld"];
        all.extend_from_slice(args);
        let output = peerrl(&all);
        assert_success(&output);
        assert!(stdout(&output).contains("wrote"), "{}", stdout(&output));
    };
    collect(&[
        "--kind",
        "random",
        "--transitions",
        "700",
        "--out",
        &file("random.hdf5"),
    ]);
    collect(&[
        "--kind",
        "medium",
        "--policy",
        &medium_policy,
        "--transitions",
        "450",
        "--out",
        &file("medium.hdf5"),
    ]);
    collect(&[
        "--kind",
        "expert",
        "--policy",
        &run_dir,
        "--transitions",
        "300",
        "--out",
        &file("expert.hdf5"),
    ]);
    collect(&[
        "--kind",
        "medium-replay",
        "--replay",
        &medium_replay,
        "--out",
        &file("mr.hdf5"),
    ]);
    collect(&[
        "--kind",
        "full-replay",
        "--replay",
        &full_replay,
        "--out",
        &file("fr.hdf5"),
    ]);
    collect(&[
        "--kind",
        "medium-expert",
        "--from",
        &file("medium.hdf5"),
        "--from",
        &file("expert.hdf5"),
        "--out",
        &file("me.hdf5"),
    ]);

    let sizes = [
        ("random.hdf5", 700),
        ("medium.hdf5", 450),
        ("expert.hdf5", 300),
        ("mr.hdf5", 500),
        ("fr.hdf5", 1000),
        ("me.hdf5", 750),
    ];
    let mut episodes = std::collections::BTreeMap::new();
    for (name, size) in sizes {
        let dataset = read_dataset(Path::new(&file(name)));
        assert_eq!(dataset.len(), size, "{name}");
        let cuts: &[usize] = if name == "me.hdf5" { &[449] } else { &[] };
        episodes.insert(name, assert_lineworld_episodes(&dataset, cuts));
        let metadata = peerrl::data::read_d4rl_metadata(Path::new(&file(name))).expect("metadata");
        assert_eq!(metadata.env_name.as_deref(), Some("lineworld"), "{name}");
        assert_eq!(
            metadata
                .attributes
                .get("peerrl_version")
                .map(String::as_str),
            Some(env!("CARGO_PKG_VERSION"))
        );
    }
    assert_eq!(
        episodes["me.hdf5"],
        episodes["medium.hdf5"] + episodes["expert.hdf5"],
        "concatenation keeps every episode apart"
    );
    let medium_expert = read_dataset(Path::new(&file("me.hdf5")));
    let medium = read_dataset(Path::new(&file("medium.hdf5")));
    let expert = read_dataset(Path::new(&file("expert.hdf5")));
    assert_eq!(&medium_expert.actions()[..450], medium.actions());
    assert_eq!(&medium_expert.actions()[450..], expert.actions());
    let metadata = peerrl::data::read_d4rl_metadata(Path::new(&file("medium.hdf5"))).unwrap();
    assert_eq!(metadata.attributes["kind"], "medium");
    assert!(
        metadata.attributes["policy"].contains("return-0"),
        "{metadata:?}"
    );
}

#[test]
fn an_online_run_resumes_from_its_resume_point_to_the_same_end() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (whole, cut) = (dir.path().join("whole"), dir.path().join("cut"));
    let extra = ["--set", "resume_every=250", "--set", "save_replay=none"];
    assert_success(&online_small(&whole, 700, &extra));
    assert_success(&online_small(&cut, 700, &extra));
    std::fs::remove_file(cut.join("summary.json")).expect("summary");
    let output = peerrl(&[
        "online",
        "--resume",
        cut.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert_success(&output);
    for file in ["train.csv", "eval.csv"] {
        let read = |d: &Path| std::fs::read_to_string(d.join(file)).expect("log");
        assert_eq!(read(&cut), read(&whole), "{file}");
    }
    assert!(cut.join("summary.json").exists());
}

#[test]
fn online_and_collect_errors_name_the_problem() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("x.hdf5").to_string_lossy().into_owned();
    let output = peerrl(&["online", "--env", "hopper", "--steps", "10", "--quiet"]);
    assert_fails_with(&output, "unknown environment `hopper`");
    let output = peerrl(&[
        "online",
        "--env",
        "lineworld",
        "--algo",
        "pic-td3",
        "--quiet",
    ]);
    assert_fails_with(&output, "peer index");
    let collect = |args: &[&str]| {
        let mut all = vec!["datasets", "collect", "--out", &out];
        all.extend_from_slice(args);
        peerrl(&all)
    };
    let output = collect(&["--env", "lineworld", "--kind", "medium_replay"]);
    assert_fails_with(&output, "unknown dataset kind `medium_replay`");
    let output = collect(&["--env", "lineworld", "--kind", "medium"]);
    assert_fails_with(&output, "--kind medium needs --policy");
    let output = collect(&["--env", "mujoco", "--kind", "random"]);
    assert_fails_with(&output, "unknown environment `mujoco`");

    let run = dir.path().join("online");
    assert_success(&online_small(&run, 600, &["--set", "save_replay=none"]));
    let output = collect(&[
        "--env",
        "gridworld",
        "--kind",
        "expert",
        "--policy",
        run.to_str().expect("utf-8"),
    ]);
    assert_fails_with(
        &output,
        "environment `gridworld` has obs_dim 2 and act_dim 2",
    );
    let policy = run.to_str().expect("utf-8");
    let output = peerrl(&["online", "--resume", policy, "--quiet"]);
    assert_fails_with(&output, "has finished");
    let output = collect(&["--env", "lineworld", "--kind", "play", "--policy", policy]);
    assert_fails_with(&output, "--kind play is not for environment `lineworld`");
    let output = collect(&["--env", "antmaze-umaze", "--kind", "diverse"]);
    assert_fails_with(&output, "trained with `peerrl online --env AntGoal`");
    let output = collect(&[
        "--env",
        "antmaze-umaze",
        "--kind",
        "goal",
        "--policy",
        policy,
    ]);
    if cfg!(feature = "mujoco") {
        assert_fails_with(
            &output,
            "environment `AntGoal` has obs_dim 29 and act_dim 8",
        );
    } else {
        assert_fails_with(&output, "needs MuJoCo");
    }
    assert!(!Path::new(&out).exists(), "nothing written on error");
}

#[test]
fn cql_trains_on_lineworld_and_reloads_for_eval() {
    let dir = tempfile::tempdir().expect("tempdir");
    let header = train_and_reload("cql", dir.path());
    for column in ["critic_loss", "td_loss", "cql_diff", "actor_loss", "alpha"] {
        assert!(header.contains(column), "{header}");
    }
}

/// Trains `algo` of the SAC-N family for 300 steps on lineworld-hard with tiny networks and
/// three critics, checks its logged columns, then reloads the run with `peerrl eval`, which must
/// reproduce the final evaluation.
fn sac_family_trains_and_evaluates_on_lineworld(algo: &str) {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join(algo);
    let out = run.to_string_lossy().into_owned();
    let mut args = vec![
        "train",
        "--algo",
        algo,
        "--dataset",
        "lineworld-hard",
        "--steps",
        "300",
        "--out",
        &out,
        "--set",
        "sac_n.hidden=[16, 16]",
        "--set",
        "sac_n.num_critics=3",
    ];
    args.extend_from_slice(&SMALL[2..]);
    assert_success(&peerrl(&args));
    let summary = summary(&run);
    assert_eq!(summary["algo"], algo);
    assert_eq!(summary["steps"], 300);
    let uses_pic = matches!(algo, "epic" | "pic-sac");
    assert_eq!(summary["peer_index_seconds"].is_null(), !uses_pic);
    let train_csv = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
    let header = train_csv.lines().next().expect("header");
    for column in [
        "critic_loss",
        "actor_loss",
        "q_data",
        "q_std",
        "entropy",
        "temperature",
    ] {
        assert!(header.contains(column), "{column} missing: {header}");
    }
    assert_eq!(
        header.contains("es_loss"),
        matches!(algo, "edac" | "epic"),
        "{header}"
    );
    for column in [
        "pic_loss",
        "q_a_star",
        "peer_action_share",
        "peer_action_chance",
        "beta",
    ] {
        assert_eq!(header.contains(column), uses_pic, "{column}: {header}");
    }
    let config = std::fs::read_to_string(run.join("config.toml")).expect("config.toml");
    assert!(config.contains("[sac_n]"), "{config}");

    let trained = summary["final_eval"]["mean_return"]
        .as_f64()
        .expect("return");
    let output = peerrl(&["eval", run.to_str().expect("utf-8"), "--episodes", "2"]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("at step 300"), "{text}");
    assert!(
        text.contains(&format!("return {trained:.2}")),
        "lineworld is deterministic, so the reloaded policy must score {trained:.2}: {text}"
    );
}

#[test]
fn sac_n_trains_on_lineworld_and_its_checkpoint_evaluates() {
    sac_family_trains_and_evaluates_on_lineworld("sac-n");
}

#[test]
fn edac_trains_on_lineworld_and_its_checkpoint_evaluates() {
    sac_family_trains_and_evaluates_on_lineworld("edac");
}

#[test]
fn epic_trains_on_lineworld_and_its_checkpoint_evaluates() {
    sac_family_trains_and_evaluates_on_lineworld("epic");
}

#[test]
fn pic_sac_trains_on_lineworld_and_its_checkpoint_evaluates() {
    sac_family_trains_and_evaluates_on_lineworld("pic-sac");
}

#[test]
fn online_sac_is_the_default_and_writes_its_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("online-sac");
    let out = run.to_string_lossy().into_owned();
    let mut args = vec![
        "online",
        "--env",
        "lineworld",
        "--steps",
        "2000",
        "--out",
        &out,
        "--set",
    ];
    args.push("sac_n.hidden=[16, 16]");
    args.extend_from_slice(&ONLINE_SMALL[2..]);
    assert_success(&peerrl(&args));
    let summary = summary(&run);
    assert_eq!(summary["algo"], "sac", "sac is the online default");
    assert_eq!(
        (summary["steps"].as_u64(), summary["updates"].as_u64()),
        (Some(2000), Some(1500))
    );
    let train_csv = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
    let header = train_csv.lines().next().expect("header");
    for column in ["critic_loss", "entropy", "temperature", "q_std"] {
        assert!(header.contains(column), "{column} missing: {header}");
    }
    assert!(!header.contains("es_loss"), "SAC has no ES term: {header}");
    let eval = std::fs::read_to_string(run.join("eval.csv")).expect("eval.csv");
    assert_eq!(
        eval.lines().count(),
        1 + 4,
        "evaluations at 500, 1000, 1500, 2000"
    );
    let sidecar = run.join("checkpoints/step_000002000.json");
    let output = peerrl(&["eval", sidecar.to_str().expect("utf-8"), "--episodes", "2"]);
    assert_success(&output);
    assert_stdout_has(&output, "at step 2000");
}

#[test]
fn bear_trains_on_lineworld_and_reloads_for_eval() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("bear");
    let mut args = vec![
        "train",
        "--algo",
        "bear",
        "--dataset",
        "lineworld-hard",
        "--steps",
        "300",
        "--out",
        run.to_str().expect("utf-8"),
        "--set",
        "bear.hidden=[16, 16]",
        "--set",
        "bear.vae_hidden=[16, 16]",
        "--set",
        "bear.warmup_steps=150",
    ];
    args.extend_from_slice(&SMALL[2..]);
    assert_success(&peerrl(&args));
    let summary = summary(&run);
    assert_eq!(summary["algo"], "bear");
    assert_eq!(summary["steps"], 300);
    let header = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
    let header = header.lines().next().expect("header");
    for column in ["critic_loss", "actor_loss", "mmd", "lagrange", "vae_loss"] {
        assert!(header.contains(column), "{header}");
    }
    let trained = summary["final_eval"]["mean_return"]
        .as_f64()
        .expect("return");
    let output = peerrl(&["eval", run.to_str().expect("utf-8"), "--episodes", "2"]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("at step 300"), "{text}");
    assert!(
        text.contains(&format!("return {trained:.2}")),
        "the best-of-samples policy is deterministic, so the reload must score {trained:.2}: \
         {text}"
    );
}

#[test]
fn runs_sharing_a_peer_cache_search_once_and_train_as_runs_without_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cache = dir.path().join("peer-cache");
    let cache_arg = cache.to_string_lossy().into_owned();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        assert_success(&train_small_with(
            "pic-td3",
            "lineworld-hard",
            &out,
            300,
            extra,
        ));
        final_checkpoint_bytes(&out, 300)
    };
    let uncached = run("uncached", &[]);
    assert!(!cache.exists(), "no cache unless asked for");
    let first = run("first", &["--peer-cache", &cache_arg]);
    let files: Vec<String> = std::fs::read_dir(&cache)
        .expect("the first run made the cache")
        .map(|entry| {
            entry
                .expect("entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    assert!(
        files[0].starts_with("peers-") && files[0].ends_with(".bin"),
        "{files:?}"
    );
    let second = run("second", &["--peer-cache", &cache_arg]);
    assert_eq!(
        first, uncached,
        "a run that searched and cached trains as one without a cache"
    );
    assert_eq!(
        second, uncached,
        "a run that read the cache trains as one that searched"
    );

    let path = cache.join(&files[0]);
    std::fs::write(&path, b"damaged").expect("damage the cache");
    let repaired = run("repaired", &["--peer-cache", &cache_arg]);
    assert_eq!(repaired, uncached, "a damaged cache file is searched again");
    assert!(std::fs::read(&path).expect("replaced").len() > 32);
}

#[test]
fn search_peers_only_fills_the_cache_and_trains_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cache = dir.path().join("cache");
    let cache_arg = cache.to_string_lossy().into_owned();
    let search = |algo: &str| {
        peerrl_in(
            dir.path(),
            &[
                "train",
                "--algo",
                algo,
                "--dataset",
                "lineworld-hard",
                "--set",
                "pic.k=4",
                "--peer-cache",
                &cache_arg,
                "--search-peers-only",
            ],
        )
    };
    let succeeds_saying = |output: Output, text: &str| {
        assert_success(&output);
        assert!(stdout(&output).contains(text), "{}", stdout(&output));
    };
    succeeds_saying(search("epic"), "K = 4: searched");
    succeeds_saying(search("pic-td3"), "K = 4: already in the cache");
    assert!(!dir.path().join("runs").exists(), "nothing was trained");
    assert_fails_with(&search("td3-bc"), "td3-bc reads no peer lists");
    let no_cache = peerrl(&["train", "--algo", "pic-td3", "--search-peers-only"]);
    assert!(
        !no_cache.status.success(),
        "a search needs somewhere to keep its lists"
    );
    assert_stderr_has(&no_cache, "--peer-cache");
}

fn final_checkpoint_bytes(run: &Path, step: u64) -> Vec<u8> {
    let path = run
        .join("checkpoints")
        .join(format!("step_{step:09}.safetensors"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn a_run_killed_at_a_random_moment_resumes_to_the_uninterrupted_weights() {
    let dir = tempfile::tempdir().expect("tempdir");
    let steps = 12_000u64;
    let run_args = |out: &Path| -> Vec<String> {
        [
            "train",
            "--algo",
            "pic-td3",
            "--dataset",
            "lineworld-hard",
            "--steps",
            &steps.to_string(),
            "--checkpoint-every",
            "500",
            "--set",
            "td3.hidden=[64, 64]",
            "--set",
            "eval_every=3000",
            "--set",
            "eval_episodes=2",
            "--quiet",
            "--out",
            out.to_str().expect("utf-8"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let straight = dir.path().join("straight");
    let args = run_args(&straight);
    assert_success(&peerrl(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
    ));

    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_peerrl"))
        .args(run_args(&killed))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawns");
    let first = killed.join("checkpoints").join("step_000000500.json");
    let started = std::time::Instant::now();
    while !first.exists() {
        assert!(
            started.elapsed().as_secs() < 120,
            "no first checkpoint after 2 minutes"
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    // A moment in the next second or so, different on every run of the test.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .subsec_nanos();
    let delay = std::time::Duration::from_millis(u64::from(nanos % 1000));
    std::thread::sleep(delay);
    assert!(
        child.try_wait().expect("waits").is_none(),
        "the run finished within {delay:?} of its first checkpoint; the test needs more steps"
    );
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    assert!(!killed.join("summary.json").exists());

    let resumed = peerrl(&[
        "train",
        "--resume",
        killed.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert_success(&resumed);
    assert_stderr_has(&resumed, "resuming pic-td3");
    assert_eq!(
        final_checkpoint_bytes(&straight, steps),
        final_checkpoint_bytes(&killed, steps),
        "weights after the kill at {delay:?} past the first checkpoint and the resume differ \
         from the uninterrupted run's"
    );
    let eval = |run: &Path| std::fs::read_to_string(run.join("eval.csv")).expect("eval.csv");
    assert_eq!(eval(&straight), eval(&killed));
}

#[test]
fn divergence_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    // A critic learning rate this large sends Adam's moments to infinity within a few steps.
    let output = peerrl(&[
        "train",
        "--algo",
        "td3-bc",
        "--dataset",
        "lineworld-hard",
        "--steps",
        "1000",
        "--set",
        "td3.critic_lr=3000",
        "--checkpoint-every",
        "1",
        "--keep-checkpoints",
        "0",
        "--quiet",
        "--out",
        run.to_str().expect("utf-8"),
    ]);
    assert_fails_with(&output, "training diverged at step");
    let message = stderr(&output);
    assert!(
        message.contains(" is inf") || message.contains(" is NaN"),
        "{message}"
    );
    let eval = peerrl(&["eval", run.to_str().expect("utf-8"), "--episodes", "1"]);
    assert_success(&eval);
}

fn venv_python() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("..");
    std::env::var_os("PEERRL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(".venv").join("bin").join("python"))
}

#[test]
fn malformed_dataset_files_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/make_h5_fixtures.py");
    let made = Command::new(venv_python())
        .arg(script)
        .arg("write")
        .arg(dir.path())
        .output()
        .expect("the fixture script runs (scripts/setup.sh makes .venv)");
    assert_success(&made);
    let expected: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("expected.json")).expect("expected.json"),
    )
    .expect("JSON");
    let malformed = expected["malformed"].as_object().expect("malformed files");
    assert!(malformed.len() >= 10);
    let out = dir.path().join("run");
    for (name, fault) in malformed {
        let file = dir.path().join(name);
        let message = fault["message"].as_str().expect("message");
        for command in [
            vec!["datasets", "info", file.to_str().expect("utf-8")],
            vec![
                "train",
                "--algo",
                "bc",
                "--dataset",
                file.to_str().expect("utf-8"),
                "--steps",
                "5",
                "--quiet",
                "--out",
                out.to_str().expect("utf-8"),
            ],
        ] {
            let output = peerrl(&command);
            assert_fails_with(&output, message);
            assert_fails_with(&output, name);
        }
    }

    let not_hdf5 = dir.path().join("notes.hdf5");
    std::fs::write(&not_hdf5, "observations,actions\n1,2\n").expect("writes");
    let output = peerrl(&["datasets", "info", not_hdf5.to_str().expect("utf-8")]);
    assert_fails_with(&output, "not an HDF5 file");
}

#[test]
fn bad_settings_and_checkpoints_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = |name: &str| dir.path().join(name).to_string_lossy().into_owned();

    let output = peerrl(&[
        "train",
        "--dataset",
        "lineworld-hard",
        "--set",
        "env=\"Pong-v5\"",
        "--quiet",
        "--out",
        &path("pong"),
    ]);
    assert_fails_with(&output, "Pong-v5");

    // lineworld's states have 1 value, gridworld's 2.
    let output = peerrl(&[
        "train",
        "--dataset",
        "lineworld-hard",
        "--set",
        "env=\"gridworld\"",
        "--quiet",
        "--out",
        &path("dims"),
    ]);
    assert_fails_with(&output, "but the dataset has");

    std::fs::write(path("broken.toml"), "algo = \"bc\"\nsteps = [1000\n").expect("writes");
    let output = peerrl(&["train", "--preset", &path("broken.toml"), "--quiet"]);
    assert_fails_with(&output, "broken.toml");

    std::fs::write(
        path("typo.toml"),
        "algo = \"bc\"\n[td3]\nactor_lr = 3e-4\ntua = 5e-3\n",
    )
    .expect("writes");
    let output = peerrl(&["train", "--preset", &path("typo.toml"), "--quiet"]);
    assert_fails_with(&output, "tua");

    // A TD3+BC run whose checkpoint holds BC's tensors.
    for (algo, run) in [("bc", "bc"), ("td3-bc", "td3")] {
        assert_success(&train_small(
            algo,
            "lineworld-hard",
            Path::new(&path(run)),
            20,
        ));
    }
    std::fs::copy(
        Path::new(&path("bc")).join("checkpoints/step_000000020.safetensors"),
        Path::new(&path("td3")).join("checkpoints/step_000000020.safetensors"),
    )
    .expect("copies");
    let output = peerrl(&["eval", &path("td3"), "--episodes", "1"]);
    assert_fails_with(&output, "its SHA-256 is");
    // A sidecar from before checksums: the tensors' names and sizes still catch it.
    forget_checksum(&Path::new(&path("td3")).join("checkpoints/step_000000020.json"));
    let output = peerrl(&["eval", &path("td3"), "--episodes", "1"]);
    assert_fails_with(&output, "was it written by another algorithm?");

    // A checkpoint of another shape: 16-16 networks where the run's config.toml says 32-32.
    assert_success(&peerrl(&[
        "train",
        "--algo",
        "td3-bc",
        "--dataset",
        "lineworld-hard",
        "--steps",
        "20",
        "--set",
        "td3.hidden=[16, 16]",
        "--quiet",
        "--out",
        &path("narrow"),
    ]));
    std::fs::copy(
        Path::new(&path("narrow")).join("checkpoints/step_000000020.safetensors"),
        Path::new(&path("td3")).join("checkpoints/step_000000020.safetensors"),
    )
    .expect("copies");
    let output = peerrl(&["eval", &path("td3"), "--episodes", "1"]);
    assert_fails_with(&output, "but the configured network needs");

    // Resuming a run whose config.toml names another algorithm than its checkpoints.
    std::fs::copy(
        Path::new(&path("td3")).join("config.toml"),
        Path::new(&path("bc")).join("config.toml"),
    )
    .expect("copies");
    let output = peerrl(&["train", "--resume", &path("bc"), "--quiet"]);
    assert_fails_with(
        &output,
        "written by bc, but the run's config.toml trains td3-bc",
    );

    let output = peerrl(&["train", "--resume", &path("nowhere"), "--quiet"]);
    assert_fails_with(&output, "nowhere");
}

#[test]
fn inputs_the_fuzzers_found_are_clear_errors() {
    let regressions = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/regressions");
    let mut replayed = 0;
    for (target, command) in [
        ("hdf5_dataset", &["datasets", "info"][..]),
        (
            "preset",
            &["train", "--set", "steps=0", "--quiet", "--preset"][..],
        ),
    ] {
        let Ok(entries) = std::fs::read_dir(regressions.join(target)) else {
            continue;
        };
        for entry in entries {
            let file = entry.expect("entry").path();
            let mut args = command.to_vec();
            args.push(file.to_str().expect("utf-8"));
            let output = peerrl(&args);
            let err = stderr(&output);
            assert!(
                matches!(output.status.code(), Some(0 | 1)) && !err.contains("panicked"),
                "{}: exit {:?}\n{err}",
                file.display(),
                output.status
            );
            replayed += 1;
        }
    }
    assert!(
        replayed >= 1,
        "no fuzz regression inputs under {}",
        regressions.display()
    );
}

fn peerrl_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_peerrl"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the peerrl binary runs")
}

/// A run's `train.csv` without its timing column (`steps_per_second`, the second).
fn train_log_without_timing(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("train.csv")).expect("train.csv written");
    text.lines()
        .map(|line| {
            let mut fields: Vec<&str> = line.split(',').collect();
            fields.remove(1);
            fields.join(",")
        })
        .collect()
}

#[test]
fn train_seeds_runs_each_seed_as_it_runs_alone_and_skips_finished_ones() {
    let dir = tempfile::tempdir().expect("tempdir");
    let seeds = dir.path().join("seeds");
    let seeds_arg = ["--seeds", "0,1,2"];
    let train_seeds =
        |extra: &[&str]| train_small_with("pic-td3", "lineworld-hard", &seeds, 400, extra);
    let first = train_seeds(&seeds_arg);
    assert_success(&first);
    assert_stdout_has(&first, "3 runs finished now, 0 finished before, 0 failed");
    for seed in ["0", "2"] {
        let alone = dir.path().join(format!("alone-{seed}"));
        let output = train_small_with("pic-td3", "lineworld-hard", &alone, 400, &["--seed", seed]);
        assert_success(&output);
        let together = seeds.join(format!("s{seed}"));
        assert_eq!(
            final_checkpoint_bytes(&together, 400),
            final_checkpoint_bytes(&alone, 400),
            "seed {seed}: the weights of a run alone"
        );
        assert_eq!(
            train_log_without_timing(&together),
            train_log_without_timing(&alone),
            "seed {seed}: the training log of a run alone"
        );
        assert_eq!(
            std::fs::read(together.join("eval.csv")).expect("eval.csv"),
            std::fs::read(alone.join("eval.csv")).expect("eval.csv"),
            "seed {seed}: the evaluations of a run alone"
        );
    }
    assert_ne!(
        final_checkpoint_bytes(&seeds.join("s0"), 400),
        final_checkpoint_bytes(&seeds.join("s1"), 400),
        "each seed trains its own run"
    );

    let again = train_seeds(&seeds_arg);
    assert_success(&again);
    assert_stdout_has(&again, "0 runs finished now, 3 finished before, 0 failed");
    let changed = train_seeds(&["--seeds", "0,1,2", "--set", "pic.delta=2"]);
    assert_fails_with(&changed, "holds a run of another configuration");
    assert_fails_with(&train_seeds(&["--seeds", "3,3"]), "seed 3 is named twice");
    let both = train_seeds(&["--seeds", "4", "--seed", "4"]);
    assert!(!both.status.success(), "--seeds and --seed do not mix");
}

#[test]
fn a_sweep_runs_resumes_reports_and_emits_a_slurm_array() {
    let dir = tempfile::tempdir().unwrap();
    let plan = r#"
        name = "small"
        algos = ["bc", "pic-td3"]
        datasets = ["lineworld-easy"]
        seeds = [0, 1]
        steps = 60
        set = ["batch_size=16", "eval_every=30", "eval_episodes=1", "checkpoint_every=30",
               "td3.hidden=[8,8]", "bc.hidden=[8,8]"]
    "#;
    std::fs::write(dir.path().join("plan.toml"), plan).unwrap();
    let sweep_dir = dir.path().join("runs/sweeps/small");

    let first = peerrl_in(dir.path(), &["sweep", "plan.toml", "--parallel", "2"]);
    assert_success(&first);
    assert!(stdout(&first).contains("4 runs finished now, 0 finished before, 0 failed"));
    let run = sweep_dir.join("lineworld-easy/pic-td3/s1");
    assert!(run.join("summary.json").exists());

    std::fs::remove_file(run.join("summary.json")).unwrap();
    let dry = peerrl_in(dir.path(), &["sweep", "runs/sweeps/small", "--dry-run"]);
    assert_success(&dry);
    let listing = stdout(&dry);
    let states: Vec<&str> = listing
        .lines()
        .map(|l| l.rsplit('\t').next().unwrap())
        .collect();
    assert_eq!(states, ["finished", "finished", "finished", "resumable"]);

    let cut = peerrl_in(
        dir.path(),
        &[
            "sweep",
            "plan.toml",
            "--plan",
            r#"algos=["bc"]"#,
            "--plan",
            "seeds=[1]",
            "--out",
            "runs/sweeps/cut",
            "--dry-run",
        ],
    );
    assert_success(&cut);
    assert_eq!(stdout(&cut).lines().count(), 1, "{}", stdout(&cut));
    assert!(stdout(&cut).contains("bc"), "{}", stdout(&cut));

    let again = peerrl_in(dir.path(), &["sweep", "plan.toml"]);
    assert_success(&again);
    assert!(stdout(&again).contains("1 runs finished now, 3 finished before, 0 failed"));
    assert!(stderr(&again).contains("resuming in"), "{}", stderr(&again));

    let report = peerrl_in(dir.path(), &["report", "runs/sweeps/small", "--timing"]);
    assert_success(&report);
    let table = stdout(&report);
    assert!(
        table.starts_with("| dataset (score) | bc | pic-td3 |"),
        "{table}"
    );
    assert!(
        table.contains("| lineworld-easy | pic-td3 | 2 | 60 |"),
        "{table}"
    );
    assert!(sweep_dir.join("plots/lineworld-easy.png").exists());

    let emit = peerrl_in(
        dir.path(),
        &[
            "sweep",
            "plan.toml",
            "--emit",
            "slurm",
            "--sbatch=--time=00:05:00",
        ],
    );
    assert_success(&emit);
    let script = std::fs::read_to_string(sweep_dir.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-3\n"), "{script}");
    assert!(script.contains("#SBATCH --time=00:05:00\n"), "{script}");
    assert!(
        script.contains(" --task \"$SLURM_ARRAY_TASK_ID\""),
        "{script}"
    );

    let task = peerrl_in(
        dir.path(),
        &["sweep", "runs/sweeps/small/manifest.json", "--task", "0"],
    );
    assert_success(&task);
    assert_stderr_has(&task, "finished already");
    assert_fails_with(
        &peerrl_in(dir.path(), &["sweep", "runs/sweeps/small", "--task", "4"]),
        "there is no run 4",
    );

    std::fs::write(
        dir.path().join("plan.toml"),
        plan.replace("steps = 60", "steps = 90"),
    )
    .unwrap();
    let manifest_before = std::fs::read(sweep_dir.join("manifest.json")).unwrap();
    assert_fails_with(
        &peerrl_in(dir.path(), &["sweep", "plan.toml"]),
        "holds a run of another configuration",
    );
    assert_eq!(
        std::fs::read(sweep_dir.join("manifest.json")).unwrap(),
        manifest_before,
        "a refused plan leaves the manifest as it was"
    );
    assert_fails_with(
        &peerrl_in(dir.path(), &["sweep", "plan.toml", "--emit", "pbs"]),
        "knows one engine, slurm",
    );
    std::fs::write(
        dir.path().join("bad.toml"),
        "algos = [\"bc\"]\nseeds = [0]\n",
    )
    .unwrap();
    assert_fails_with(
        &peerrl_in(dir.path(), &["sweep", "bad.toml"]),
        "missing field `datasets`",
    );
}

#[test]
fn analyze_in_distribution_writes_the_ratio_of_every_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_arg = run.to_str().unwrap();
    let trained = peerrl(&[
        "train",
        "--algo",
        "bc",
        "--dataset",
        "lineworld-medium",
        "--steps",
        "200",
        "--checkpoint-every",
        "100",
        "--keep-checkpoints",
        "0",
        "--set",
        "bc.hidden=[16,16]",
        "--set",
        "eval_every=200",
        "--set",
        "eval_episodes=1",
        "--out",
        run_arg,
        "--quiet",
    ]);
    assert_success(&trained);
    let out = dir.path().join("analysis");
    let analysed = peerrl(&[
        "analyze",
        "in-distribution",
        run_arg,
        "--states",
        "300",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&analysed);
    let table = stdout(&analysed);
    assert!(table.starts_with("τ_a = "), "{table}");
    assert_eq!(
        table
            .lines()
            .filter(|l| l.starts_with("| bc (seed 0) |"))
            .count(),
        2,
        "{table}"
    );
    assert!(
        table.contains(&format!("| bc (seed 0) | {run_arg} | 200 |")),
        "{table}"
    );
    let csv = std::fs::read_to_string(out.join("in_distribution.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(out.join("in_distribution.png").exists());
    let local = peerrl(&[
        "analyze",
        "in-distribution",
        run_arg,
        "--states",
        "300",
        "--against",
        "neighbour-states",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&local);
    assert_stdout_has(&local, "against the nearest states' dataset actions");
    let unknown = peerrl(&["analyze", "in-distribution", run_arg, "--against", "nearby"]);
    assert_eq!(unknown.status.code(), Some(2), "a usage error");
    assert_stderr_has(&unknown, "unknown action set");
    assert_fails_with(
        &peerrl(&["analyze", "in-distribution", run_arg, "--states", "0"]),
        "states and neighbours must be at least 1",
    );
    assert_fails_with(
        &peerrl(&["analyze", "in-distribution", "/no/such/run"]),
        "/no/such/run",
    );
}

#[test]
fn analyze_coupling_reads_a_sweep_and_draws_its_heatmaps() {
    let dir = tempfile::tempdir().unwrap();
    let plan = r#"
        algos = ["epic"]
        datasets = ["lineworld-easy"]
        seeds = [0]
        steps = 40
        set = ["batch_size=16", "eval_every=40", "eval_episodes=1", "sac_n.hidden=[8,8]"]
        [grid]
        "pic.delta" = [0.0, 1.0]
    "#;
    std::fs::write(dir.path().join("coupling.toml"), plan).unwrap();
    assert_success(&peerrl_in(dir.path(), &["sweep", "coupling.toml"]));
    let analysed = peerrl_in(
        dir.path(),
        &[
            "analyze",
            "coupling",
            "runs/sweeps/coupling",
            "--pairs",
            "50",
            "--out",
            "an",
        ],
    );
    assert_success(&analysed);
    let rows: Vec<String> = stdout(&analysed)
        .lines()
        .filter(|l| l.starts_with("| epic | 10 |"))
        .map(str::to_string)
        .collect();
    assert_eq!(rows.len(), 2, "{}", stdout(&analysed));
    for metric in ["q_min", "q_std", "q_clip"] {
        assert!(
            dir.path()
                .join(format!("an/coupling_{metric}.png"))
                .exists()
        );
    }
    assert_eq!(
        std::fs::read_to_string(dir.path().join("an/coupling.csv"))
            .unwrap()
            .lines()
            .count(),
        3
    );
    assert_fails_with(
        &peerrl_in(
            dir.path(),
            &[
                "analyze",
                "coupling",
                "runs/sweeps/coupling",
                "--actions",
                "best",
            ],
        ),
        "policy, dataset or uniform",
    );
    assert_fails_with(
        &peerrl_in(
            dir.path(),
            &["analyze", "coupling", "runs/sweeps/coupling", "--step", "7"],
        ),
        "no checkpoint at step 7",
    );
}

#[test]
fn every_peer_metric_trains_and_an_unknown_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    for metric in ["raw", "norm", "pca", "embed"] {
        let out = dir.path().join(metric);
        let trained = peerrl(&[
            "train",
            "--algo",
            "pic-td3",
            "--dataset",
            "gridworld",
            "--peer-metric",
            metric,
            "--steps",
            "50",
            "--set",
            "td3.hidden=[8,8]",
            "--set",
            "pic.embed_steps=50",
            "--set",
            "pic.embed_hidden=16",
            "--set",
            "eval_every=50",
            "--set",
            "eval_episodes=1",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        assert_success(&trained);
        let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
        assert!(
            config.contains(&format!("metric = \"{metric}\"")),
            "{config}"
        );
    }
    assert_fails_with(
        &peerrl(&["train", "--peer-metric", "cosine", "--steps", "10"]),
        "unknown peer metric `cosine`",
    );
}

#[test]
fn finetune_continues_an_offline_agent_online_and_reports_both_scores() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("offline");
    let run_arg = run.to_str().unwrap();
    assert_success(&peerrl(&[
        "train",
        "--algo",
        "pic-td3",
        "--dataset",
        "lineworld-hard",
        "--steps",
        "100",
        "--set",
        "td3.hidden=[16,16]",
        "--set",
        "eval_every=100",
        "--set",
        "eval_episodes=1",
        "--out",
        run_arg,
        "--quiet",
    ]));
    let out = dir.path().join("online");
    let tuned = peerrl(&[
        "finetune",
        run_arg,
        "--steps",
        "120",
        "--eval-every",
        "60",
        "--eval-episodes",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_success(&tuned);
    let text = stdout(&tuned);
    assert!(
        text.contains("pic-td3 in lineworld: 100 offline steps, then 120 online steps"),
        "{text}"
    );
    assert!(
        text.contains("offline: return") && text.contains("online:  return"),
        "{text}"
    );
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"online_steps\": 120"), "{summary}");
    assert!(out.join("checkpoints/step_000000120.json").exists());
    let evaluated = peerrl(&["eval", out.to_str().unwrap(), "--episodes", "1"]);
    assert_success(&evaluated);
    assert_fails_with(
        &peerrl(&[
            "finetune",
            run_arg,
            "--steps",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]),
        "already holds a fine-tuning run",
    );
    let elsewhere = dir.path().join("elsewhere");
    assert_fails_with(
        &peerrl(&[
            "finetune",
            run_arg,
            "--env",
            "gridworld",
            "--steps",
            "5",
            "--out",
            elsewhere.to_str().unwrap(),
        ]),
        "environment `gridworld` has obs_dim 2",
    );
    assert!(!elsewhere.exists(), "a refused run writes nothing");

    let resumable = dir.path().join("resumable");
    let resumable_arg = resumable.to_str().unwrap();
    assert_success(&peerrl(&[
        "finetune",
        run_arg,
        "--steps",
        "500",
        "--eval-every",
        "250",
        "--eval-episodes",
        "1",
        "--resume-every",
        "100",
        "--out",
        resumable_arg,
        "--quiet",
    ]));
    let eval_csv = std::fs::read_to_string(resumable.join("eval.csv")).unwrap();
    std::fs::remove_file(resumable.join("summary.json")).unwrap();
    let resumed = peerrl(&["finetune", "--resume", resumable_arg, "--quiet"]);
    assert_success(&resumed);
    assert_stdout_has(&resumed, "100 offline steps, then 500 online steps");
    assert_eq!(
        std::fs::read_to_string(resumable.join("eval.csv")).unwrap(),
        eval_csv
    );
    assert_fails_with(
        &peerrl(&["finetune", "--resume", resumable_arg]),
        "has finished",
    );
}

#[test]
fn a_run_directory_in_use_by_a_live_process_is_refused_and_left_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_arg = run.to_str().unwrap();
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--algo",
            "bc",
            "--dataset",
            "lineworld-easy",
            "--steps",
            "40",
            "--set",
            "bc.hidden=[8,8]",
            "--set",
            "eval_every=40",
            "--set",
            "eval_episodes=1",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        peerrl(&args)
    };
    assert_success(&train(&["--out", run_arg]));
    assert!(!run.join("run.lock").exists(), "released at the end");
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    std::fs::write(
        run.join("run.lock"),
        format!("{} {}\n", std::process::id(), host.trim()),
    )
    .unwrap();
    assert_fails_with(
        &train(&["--out", run_arg, "--seed", "3"]),
        &format!("is in use by peerrl process {}", std::process::id()),
    );
    assert_eq!(
        std::fs::read_to_string(run.join("config.toml")).unwrap(),
        config,
        "the running run's configuration is not overwritten"
    );
    std::fs::remove_file(run.join("summary.json")).unwrap();
    assert_fails_with(&peerrl(&["train", "--resume", run_arg]), "is in use");
}

fn flip_last_byte(file: &Path) {
    let mut bytes = std::fs::read(file).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x01;
    std::fs::write(file, bytes).unwrap();
}

fn forget_checksum(sidecar: &Path) {
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sidecar).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("tensors_sha256");
    std::fs::write(sidecar, serde_json::to_vec_pretty(&json).unwrap()).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &to.join(entry.file_name()));
        } else {
            std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
        }
    }
}

const ALIGNED: &[&str] = &["--set", "eval_every=100", "--checkpoint-every", "100"];

#[test]
fn datasets_make_and_collect_refuse_an_existing_out_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("mine.hdf5");
    let file_arg = file.to_str().unwrap();
    std::fs::write(&file, "a user's file").unwrap();
    let make = |extra: &[&str]| {
        let mut args = vec!["datasets", "make", "lineworld-hard", "--out", file_arg];
        args.extend_from_slice(extra);
        peerrl(&args)
    };
    let collect = |extra: &[&str]| {
        let mut args = vec![
            "datasets",
            "collect",
            "--env",
            "lineworld",
            "--kind",
            "random",
            "--transitions",
            "50",
            "--out",
            file_arg,
        ];
        args.extend_from_slice(extra);
        peerrl(&args)
    };
    for refused in [make(&[]), collect(&[])] {
        assert_fails_with(&refused, &format!("{file_arg} exists already"));
        assert_stderr_has(&refused, "pass --force");
        assert_eq!(std::fs::read(&file).unwrap(), b"a user's file");
    }

    assert_success(&make(&["--force"]));
    assert_eq!(read_dataset(&file).len(), 10_000);
    assert_success(&collect(&["--force"]));
    assert_eq!(read_dataset(&file).len(), 50);
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["mine.hdf5"], "no temporary file is left beside it");
    assert_fails_with(
        &peerrl(&[
            "datasets",
            "make",
            "lineworld-hard",
            "--out",
            dir.path().to_str().unwrap(),
            "--force",
        ]),
        "is a directory",
    );
}

#[test]
fn runs_and_sweeps_refuse_a_directory_that_is_not_theirs() {
    let dir = tempfile::tempdir().unwrap();
    let agent = dir.path().join("agent");
    assert_success(&train_small("td3-bc", "lineworld-hard", &agent, 20));
    let mine = dir.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("config.toml"), "[tool]\nname = \"mine\"\n").unwrap();
    std::fs::write(mine.join("train.csv"), "my,data\n").unwrap();
    let untouched = |what: &str| {
        let mut names: Vec<_> = std::fs::read_dir(&mine)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        names.sort();
        assert_eq!(names, ["config.toml", "train.csv"], "{what}");
        assert_eq!(
            std::fs::read_to_string(mine.join("config.toml")).unwrap(),
            "[tool]\nname = \"mine\"\n",
            "{what}"
        );
        assert_eq!(
            std::fs::read_to_string(mine.join("train.csv")).unwrap(),
            "my,data\n",
            "{what}"
        );
    };
    let mine_arg = mine.to_str().unwrap();
    assert_fails_with(
        &train_small("td3-bc", "lineworld-hard", &mine, 20),
        "is not a peerrl train run directory (its config.toml is not a `peerrl train` \
         configuration)",
    );
    untouched("train");
    assert_fails_with(
        &peerrl_in(&mine, &["train", "--steps", "20", "--out", ".", "--quiet"]),
        ". is not empty and is not a peerrl train run directory",
    );
    untouched("train --out .");
    assert_fails_with(
        &online_small(&mine, 20, &[]),
        "is not a peerrl online run directory",
    );
    untouched("online");
    assert_fails_with(
        &peerrl(&[
            "finetune",
            agent.to_str().unwrap(),
            "--steps",
            "10",
            "--out",
            mine_arg,
        ]),
        "a fine-tuning run starts in a new or empty directory",
    );
    untouched("finetune");
    let plan = dir.path().join("plan.toml");
    std::fs::write(
        &plan,
        "algos = [\"bc\"]\ndatasets = [\"lineworld-hard\"]\nseeds = [0]\nsteps = 20\n",
    )
    .unwrap();
    assert_fails_with(
        &peerrl(&["sweep", plan.to_str().unwrap(), "--out", mine_arg]),
        "is not a peerrl sweep directory (it has no manifest.json)",
    );
    untouched("sweep");

    let another_seed = train_small_with("td3-bc", "lineworld-hard", &agent, 20, &["--seed", "1"]);
    assert_fails_with(&another_seed, "already holds a finished run");
}

#[test]
fn eval_refuses_a_checkpoint_whose_tensors_changed_and_warns_about_one_without_a_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    assert_success(&train_small_with(
        "td3-bc",
        "lineworld-hard",
        &run,
        200,
        ALIGNED,
    ));
    let tensors = run.join("checkpoints/step_000000200.safetensors");
    let sidecar = run.join("checkpoints/step_000000200.json");
    let good = std::fs::read(&tensors).unwrap();
    let recorded: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&sidecar).unwrap()).unwrap();
    assert_eq!(recorded["tensors_sha256"].as_str().unwrap().len(), 64);

    flip_last_byte(&tensors);
    assert_eq!(std::fs::read(&tensors).unwrap().len(), good.len());
    let refused = peerrl(&["eval", run.to_str().unwrap(), "--episodes", "1"]);
    assert_fails_with(
        &refused,
        &format!("checkpoint {}: its SHA-256 is", tensors.display()),
    );
    assert!(stdout(&refused).is_empty(), "{}", stdout(&refused));

    std::fs::write(&tensors, &good).unwrap();
    forget_checksum(&sidecar);
    let unverified = peerrl(&["eval", run.to_str().unwrap(), "--episodes", "1"]);
    assert_success(&unverified);
    assert_stderr_has(
        &unverified,
        &format!("warning: {} is loaded unverified", tensors.display()),
    );
}

#[test]
fn a_resume_skips_a_corrupted_newest_checkpoint_and_goes_on_from_the_one_before() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    assert_success(&train_small_with(
        "pic-td3",
        "lineworld-hard",
        &whole,
        300,
        ALIGNED,
    ));
    let cut = dir.path().join("cut");
    copy_dir(&whole, &cut);
    std::fs::remove_file(cut.join("summary.json")).unwrap();
    let newest = cut.join("checkpoints/step_000000300.safetensors");
    flip_last_byte(&newest);

    let resumed = peerrl(&["train", "--resume", cut.to_str().unwrap(), "--quiet"]);
    assert_success(&resumed);
    let err = stderr(&resumed);
    assert!(
        err.contains(&format!(
            "warning: skipping an unreadable checkpoint: checkpoint {}: its SHA-256 is",
            newest.display()
        )),
        "{err}"
    );
    assert!(err.contains("at step 200 of 300"), "{err}");
    assert_runs_end_alike(&cut, &whole, 300);
}

#[test]
fn a_finished_run_extended_by_resume_steps_is_the_longer_run() {
    let dir = tempfile::tempdir().unwrap();
    let direct = dir.path().join("direct");
    assert_success(&train_small_with(
        "pic-td3",
        "lineworld-hard",
        &direct,
        600,
        ALIGNED,
    ));
    let extended = dir.path().join("extended");
    let extended_arg = extended.to_str().unwrap();
    assert_success(&train_small_with(
        "pic-td3",
        "lineworld-hard",
        &extended,
        300,
        ALIGNED,
    ));
    let train_csv_before = std::fs::read_to_string(extended.join("train.csv")).unwrap();
    let eval_csv_before = std::fs::read_to_string(extended.join("eval.csv")).unwrap();

    let shorter = peerrl(&["train", "--resume", extended_arg, "--steps", "200"]);
    assert_fails_with(&shorter, "--steps 200 is fewer than the 300 steps");
    assert_eq!(summary(&extended)["steps"], 300);

    let longer = peerrl(&[
        "train",
        "--resume",
        extended_arg,
        "--steps",
        "600",
        "--quiet",
    ]);
    assert_success(&longer);
    assert_stderr_has(
        &longer,
        &format!("extending {extended_arg} from 300 to 600 steps"),
    );
    assert_eq!(summary(&extended)["steps"], 600);
    assert_eq!(summary(&extended)["resumed_at_step"], 300);
    assert_eq!(
        final_checkpoint_bytes(&extended, 600),
        final_checkpoint_bytes(&direct, 600),
        "the weights of a run trained for 600 steps from the start"
    );
    let train_csv = std::fs::read_to_string(extended.join("train.csv")).unwrap();
    let eval_csv = std::fs::read_to_string(extended.join("eval.csv")).unwrap();
    assert!(
        train_csv.starts_with(&train_csv_before),
        "train.csv continues"
    );
    assert!(eval_csv.starts_with(&eval_csv_before), "eval.csv continues");
    assert_eq!(
        eval_csv,
        std::fs::read_to_string(direct.join("eval.csv")).unwrap()
    );
    assert_eq!(
        train_csv_without_timing(&extended),
        train_csv_without_timing(&direct)
    );
    assert_eq!(
        std::fs::read_to_string(extended.join("config.toml")).unwrap(),
        std::fs::read_to_string(direct.join("config.toml")).unwrap()
    );
}

#[test]
fn extending_an_iql_run_whose_learning_rate_anneals_over_its_steps_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("iql");
    let run_arg = run.to_str().unwrap();
    let hidden = ["--set", "iql.hidden=[16,16]"];
    assert_success(&train_small_with(
        "iql",
        "lineworld-hard",
        &run,
        100,
        &hidden,
    ));
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let summary_json = std::fs::read_to_string(run.join("summary.json")).unwrap();
    assert_fails_with(
        &peerrl(&["train", "--resume", run_arg, "--steps", "200"]),
        "iql.actor_lr_schedule = \"cosine\" anneals the actor's learning rate over the run's \
         100 steps",
    );
    assert_eq!(
        std::fs::read_to_string(run.join("config.toml")).unwrap(),
        config
    );
    assert_eq!(
        std::fs::read_to_string(run.join("summary.json")).unwrap(),
        summary_json
    );

    let constant = dir.path().join("constant");
    let schedule = [
        "--set",
        "iql.hidden=[16,16]",
        "--set",
        "iql.actor_lr_schedule=\"constant\"",
    ];
    assert_success(&train_small_with(
        "iql",
        "lineworld-hard",
        &constant,
        100,
        &schedule,
    ));
    let extended = peerrl(&[
        "train",
        "--resume",
        constant.to_str().unwrap(),
        "--steps",
        "200",
        "--quiet",
    ]);
    assert_success(&extended);
    assert_eq!(summary(&constant)["steps"], 200);
}

#[test]
fn a_deterministic_iql_run_with_a_schedule_of_its_own_reloads_and_extends_as_a_longer_run() {
    let dir = tempfile::tempdir().unwrap();
    let settings = [
        "--set",
        "iql.hidden=[16,16]",
        "--set",
        "iql.actor=\"deterministic\"",
        "--set",
        "iql.actor_lr_schedule_steps=1000",
        "--set",
        "eval_every=100",
        "--checkpoint-every",
        "100",
    ];
    let direct = dir.path().join("direct");
    assert_success(&train_small_with(
        "iql",
        "lineworld-hard",
        &direct,
        200,
        &settings,
    ));
    let extended = dir.path().join("extended");
    let extended_arg = extended.to_str().unwrap();
    assert_success(&train_small_with(
        "iql",
        "lineworld-hard",
        &extended,
        100,
        &settings,
    ));
    let config = std::fs::read_to_string(extended.join("config.toml")).unwrap();
    assert!(config.contains("actor = \"deterministic\""), "{config}");
    assert!(
        config.contains("actor_lr_schedule_steps = 1000"),
        "{config}"
    );

    let trained = summary(&extended)["final_eval"]["mean_return"]
        .as_f64()
        .expect("return");
    let output = peerrl(&["eval", extended_arg, "--episodes", "2"]);
    assert_success(&output);
    let text = stdout(&output);
    assert!(text.contains("at step 100"), "{text}");
    assert!(
        text.contains(&format!("return {trained:.2}")),
        "lineworld is deterministic, so the reloaded policy must score {trained:.2}: {text}"
    );

    assert_success(&peerrl(&[
        "train",
        "--resume",
        extended_arg,
        "--steps",
        "200",
        "--quiet",
    ]));
    assert_runs_end_alike(&direct, &extended, 200);
    let lr = |run: &Path| {
        let text = std::fs::read_to_string(run.join("train.csv")).unwrap();
        let column = text
            .lines()
            .next()
            .and_then(|h| h.split(',').position(|c| c == "actor_lr"))
            .expect("an actor_lr column");
        let last = text.lines().last().unwrap().split(',').nth(column).unwrap();
        last.parse::<f64>().unwrap()
    };
    assert!(
        lr(&extended) > 1e-4,
        "at step 200 of 1000 the cosine is still high, not 0 as over the run's own steps"
    );
}

#[test]
fn return_range_reward_normalization_trains_on_rewards_rescaled_to_a_return_spread_of_1000() {
    // lineworld-hard's episode returns are 0 and 100, so r / 100 · 1000 is 10 r exactly.
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, setting: &str| {
        let out = dir.path().join(name);
        let extra = ["--set", "eval_every=100", "--set", setting];
        assert_success(&train_small_with(
            "td3-bc",
            "lineworld-hard",
            &out,
            200,
            &extra,
        ));
        out
    };
    let normalized = run("normalized", "reward_normalization=return_range");
    let scaled = run("scaled", "reward_scale=10");
    let plain = run("plain", "reward_scale=1");
    assert_runs_end_alike(&normalized, &scaled, 200);
    assert_ne!(
        final_checkpoint_bytes(&normalized, 200),
        final_checkpoint_bytes(&plain, 200)
    );
    let config = std::fs::read_to_string(normalized.join("config.toml")).unwrap();
    assert!(
        config.contains("reward_normalization = \"return_range\""),
        "{config}"
    );
}

/// Runs `peerrl args` with its stdout a pipe whose reading end is already closed, as after
/// `| head -1` has read its line; stderr is captured.
fn peerrl_into_a_closed_pipe(args: &[&str]) -> Output {
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    Command::new(env!("CARGO_BIN_EXE_peerrl"))
        .args(args)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("the peerrl binary runs")
}

#[test]
fn an_agent_sent_to_an_environment_of_other_dimensions_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("lineworld");
    assert_success(&train_small("td3-bc", "lineworld-hard", &run, 20));
    let run = run.to_str().unwrap();
    let message = "has obs_dim 1 and act_dim 1, but environment `gridworld` has obs_dim 2";
    let output = peerrl(&["eval", run, "--env", "gridworld", "--episodes", "1"]);
    assert_fails_with(&output, message);
    let analysis = dir.path().join("analysis");
    let output = peerrl(&[
        "analyze",
        "in-distribution",
        run,
        "--env",
        "gridworld",
        "--states",
        "10",
        "--out",
        analysis.to_str().unwrap(),
    ]);
    assert_fails_with(&output, message);
    assert!(!analysis.exists(), "nothing written");
}

#[test]
fn a_closed_stdout_ends_the_program_quietly_with_exit_0() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("lineworld");
    assert_success(&train_small("td3-bc", "lineworld-hard", &run, 20));
    for args in [
        &["datasets", "list"][..],
        &["inspect", run.to_str().unwrap()][..],
    ] {
        let output = peerrl_into_a_closed_pipe(args);
        assert_eq!(
            output.status.code(),
            Some(0),
            "{args:?}: {}",
            stderr(&output)
        );
        assert_eq!(stderr(&output), "", "{args:?}");
    }
}

#[test]
fn zero_evaluation_episodes_are_refused() {
    let output = peerrl(&["eval", "runs/any", "--episodes", "0"]);
    assert_eq!(output.status.code(), Some(2), "a usage error");
    let err = stderr(&output);
    assert!(
        err.contains("invalid value '0' for '--episodes <EPISODES>': must be at least 1"),
        "{err}"
    );
    let output = peerrl(&["finetune", "runs/any", "--eval-episodes", "0"]);
    assert_eq!(output.status.code(), Some(2), "a usage error");
    assert!(stderr(&output).contains("'--eval-episodes <EVAL_EPISODES>': must be at least 1"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    for source in [
        ["train", "--dataset", "lineworld-hard"],
        ["online", "--env", "lineworld"],
    ] {
        let mut args = source.to_vec();
        args.extend(["--set", "eval_episodes=0", "--quiet", "--out", out]);
        assert_fails_with(&peerrl(&args), "`eval_episodes` must be at least 1");
    }
    assert!(!Path::new(out).exists(), "nothing written");
}

#[test]
fn settings_the_algorithm_never_reads_are_named_in_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("td3-bc");
    let output = train_small_with(
        "td3-bc",
        "lineworld-hard",
        &run,
        20,
        &["--set", "sac_n.num_critics=5", "--set", "td3.alpha=2"],
    );
    assert_success(&output);
    let err = stderr(&output);
    assert!(
        err.contains(
            "warning: td3-bc does not read `sac_n.num_critics`; the setting has no effect"
        ),
        "{err}"
    );
    assert!(!err.contains("td3.alpha"), "TD3+BC reads [td3]: {err}");
    assert!(run.join("summary.json").exists(), "the run goes on");

    let preset = dir.path().join("epic.toml");
    std::fs::write(
        &preset,
        "algo = \"epic\"\nsteps = 20\n[sac_n]\nnum_critics = 3\nhidden = [8]\n[pic]\nk = 3\n",
    )
    .unwrap();
    let output = train_small_with(
        "pic-td3",
        "lineworld-hard",
        &dir.path().join("pic-td3"),
        20,
        &["--preset", preset.to_str().unwrap()],
    );
    assert_success(&output);
    let err = stderr(&output);
    for key in ["sac_n.num_critics", "sac_n.hidden"] {
        assert!(
            err.contains(&format!(
                "warning: pic-td3 does not read `{key}` (set in {})",
                preset.display()
            )),
            "{err}"
        );
    }
    assert!(!err.contains("pic.k"), "PIC-TD3 reads [pic]: {err}");
}

#[test]
fn a_mistyped_builtin_dataset_name_is_answered_with_the_real_names() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data.hdf5");
    let names = "built-in datasets: lineworld-easy, lineworld-random, lineworld-medium, \
                 lineworld-hard, gridworld";
    for args in [
        &["train", "--dataset", "lineworld-hrad", "--quiet"][..],
        &[
            "datasets",
            "make",
            "lineworld-hrad",
            "--out",
            out.to_str().unwrap(),
        ][..],
        &["datasets", "info", "lineworld-hrad"][..],
    ] {
        let output = peerrl_in(dir.path(), args);
        assert_fails_with(&output, "(did you mean `lineworld-hard`?)");
        assert_fails_with(&output, names);
    }
    assert!(!out.exists(), "nothing written");
    assert!(!dir.path().join("runs").exists(), "no run directory made");
}

fn bc_args(steps: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = [
        "train",
        "--algo",
        "bc",
        "--dataset",
        "lineworld-hard",
        "--steps",
        steps,
        "--set",
        "bc.hidden=[8,8]",
        "--set",
        "log_every=500",
        "--out",
        out.to_str().expect("utf-8"),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn progress_lines(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.contains(" steps/s, eta "))
        .collect()
}

#[test]
fn progress_comes_as_one_line_per_evaluation_when_stderr_is_not_a_terminal() {
    let dir = tempfile::tempdir().expect("tempdir");
    let extra = ["--set", "eval_every=200", "--set", "eval_episodes=1"];
    let args = bc_args("600", &dir.path().join("run"), &extra);
    let output = peerrl(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_success(&output);
    let err = stderr(&output);
    let lines = progress_lines(&err);
    assert_eq!(lines.len(), 3, "one line per evaluation:\n{err}");
    for (line, step) in lines.iter().zip([200, 400, 600]) {
        assert!(
            line.starts_with(&format!("bc: step {step}/600 (")),
            "{line}"
        );
        for part in [
            " steps/s, eta ",
            &format!("evaluation at step {step}: return "),
            ", normalised score n/a",
        ] {
            assert!(line.contains(part), "`{part}` missing from {line}");
        }
        assert!(!line.contains("/s.") && !line.contains("NaN"), "{line}");
    }

    let quiet = bc_args(
        "600",
        &dir.path().join("quiet"),
        &[&extra[..], &["--quiet"]].concat(),
    );
    let output = peerrl(&quiet.iter().map(String::as_str).collect::<Vec<_>>());
    assert_success(&output);
    assert!(progress_lines(&stderr(&output)).is_empty());
}

/// A `peerrl` process started in `dir` with `args`, stderr read line by line.
struct Watched {
    child: std::process::Child,
    stderr: std::io::Lines<std::io::BufReader<std::process::ChildStderr>>,
    seen: Vec<String>,
}

impl Watched {
    fn start(dir: &Path, args: &[String]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_peerrl"))
            .args(args)
            .current_dir(dir)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawns");
        let stderr = child.stderr.take().expect("piped");
        Watched {
            child,
            stderr: std::io::BufRead::lines(std::io::BufReader::new(stderr)),
            seen: Vec::new(),
        }
    }

    /// Reads stderr up to a line holding `text`.
    fn wait_for(&mut self, text: &str) {
        for line in self.stderr.by_ref() {
            let line = line.expect("stderr reads");
            let found = line.contains(text);
            self.seen.push(line);
            if found {
                return;
            }
        }
        panic!("no line with `{text}`:\n{}", self.seen.join("\n"));
    }

    /// Sends `signal` (a name for kill(1)), reads stderr to its end and returns the exit code
    /// and everything stderr said.
    fn signal_and_wait(mut self, signal: &str) -> (Option<i32>, String) {
        let sent = Command::new("kill")
            .args([format!("-{signal}"), self.child.id().to_string()])
            .status()
            .expect("kill runs");
        assert!(sent.success());
        for line in self.stderr.by_ref() {
            self.seen.push(line.expect("stderr reads"));
        }
        let status = self.child.wait().expect("waits");
        (status.code(), self.seen.join("\n"))
    }
}

/// The command a stopped run printed to resume it, as its words.
fn resume_command(stderr: &str) -> Vec<String> {
    let line = stderr
        .lines()
        .find_map(|l| l.strip_prefix("resume with: "))
        .unwrap_or_else(|| panic!("no resume command:\n{stderr}"));
    line.split(' ').map(str::to_string).collect()
}

fn run_resume_command(dir: &Path, words: &[String]) -> Output {
    Command::new(&words[0])
        .args(&words[1..])
        .current_dir(dir)
        .output()
        .expect("the resume command runs")
}

/// Two runs of `steps` steps end alike: the same final checkpoint bytes, the same `eval.csv`,
/// the same `train.csv` but for its timing column.
fn assert_runs_end_alike(a: &Path, b: &Path, steps: u64) {
    assert_eq!(
        final_checkpoint_bytes(a, steps),
        final_checkpoint_bytes(b, steps)
    );
    let eval = |run: &Path| std::fs::read_to_string(run.join("eval.csv")).expect("eval.csv");
    assert_eq!(eval(a), eval(b));
    assert_eq!(train_csv_without_timing(a), train_csv_without_timing(b));
}

fn train_csv_without_timing(run: &Path) -> String {
    let text = std::fs::read_to_string(run.join("train.csv")).expect("train.csv");
    let timing = text
        .lines()
        .next()
        .and_then(|h| h.split(',').position(|c| c == "steps_per_second"))
        .expect("a steps_per_second column");
    text.lines()
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            [&cells[..timing], &cells[timing + 1..]].concat().join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn file_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn sigterm_mid_run_writes_a_checkpoint_whose_resume_ends_as_the_uninterrupted_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let extra = [
        "--set",
        "eval_every=3000",
        "--set",
        "eval_episodes=1",
        "--checkpoint-every",
        "10000",
        "--keep-checkpoints",
        "2",
    ];
    let straight = dir.path().join("straight");
    let args = bc_args("30000", &straight, &[&extra[..], &["--quiet"]].concat());
    assert_success(&peerrl(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
    ));

    let stopped = dir.path().join("stopped");
    let mut run = Watched::start(dir.path(), &bc_args("30000", &stopped, &extra));
    run.wait_for("evaluation at step 3000:");
    let (code, err) = run.signal_and_wait("TERM");
    assert_eq!(code, Some(143), "{err}");
    assert!(!stopped.join("run.lock").exists(), "{err}");
    assert!(
        !stopped.join("summary.json").exists(),
        "stopped before its end"
    );
    let step: u64 = err
        .lines()
        .find_map(|l| l.strip_prefix("SIGTERM: stopped after step "))
        .and_then(|rest| rest.split(',').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no stop line:\n{err}"));
    assert!((3000..30000).contains(&step), "{err}");
    let sidecar = stopped.join(format!("checkpoints/step_{step:09}.json"));
    assert!(
        sidecar.exists() || step.is_multiple_of(10000),
        "the stop's checkpoint: {err}"
    );
    let resume = resume_command(&err);
    let expected = [
        env!("CARGO_BIN_EXE_peerrl"),
        "train",
        "--resume",
        stopped.to_str().expect("utf-8"),
    ];
    assert_eq!(resume, expected, "{err}");

    let resumed = run_resume_command(dir.path(), &resume);
    assert_success(&resumed);
    assert_runs_end_alike(&straight, &stopped, 30000);
    assert_eq!(
        file_names(&straight.join("checkpoints")),
        file_names(&stopped.join("checkpoints")),
        "the stop's own checkpoint is gone, the kept ones are the same"
    );
}

#[test]
fn sigint_stops_an_online_run_at_an_episode_end_with_exit_130_and_it_resumes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let online = |out: &Path, quiet: bool| -> Vec<String> {
        let mut args: Vec<String> = [
            "online",
            "--env",
            "lineworld",
            "--algo",
            "td3",
            "--steps",
            "30000",
            "--set",
            "td3.hidden=[16, 16]",
            "--set",
            "batch_size=64",
            "--set",
            "warmup_steps=500",
            "--set",
            "eval_every=3000",
            "--set",
            "eval_episodes=1",
            "--set",
            "save_replay=none",
            "--out",
            out.to_str().expect("utf-8"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        if quiet {
            args.push("--quiet".to_string());
        }
        args
    };
    let straight = dir.path().join("straight");
    let args = online(&straight, true);
    assert_success(&peerrl(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
    ));

    let stopped = dir.path().join("stopped");
    let mut run = Watched::start(dir.path(), &online(&stopped, false));
    run.wait_for("evaluation at step 3000:");
    let (code, err) = run.signal_and_wait("INT");
    assert_eq!(code, Some(130), "{err}");
    assert!(!stopped.join("run.lock").exists(), "{err}");
    assert!(
        err.contains("SIGINT: stopped after step ") && err.contains("/resume/step_"),
        "{err}"
    );
    let resume = resume_command(&err);
    assert_eq!(resume[1..3], ["online", "--resume"], "{err}");

    assert_success(&run_resume_command(dir.path(), &resume));
    for file in [
        "train.csv",
        "eval.csv",
        "checkpoints/step_000030000.safetensors",
    ] {
        let read = |d: &Path| std::fs::read(d.join(file)).expect("written");
        assert_eq!(read(&straight), read(&stopped), "{file}");
    }
}

#[test]
fn sigterm_stops_a_sweep_whose_workers_leave_checkpoints_and_its_rerun_finishes_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let plan = r#"
        name = "signalled"
        algos = ["bc"]
        datasets = ["lineworld-hard"]
        seeds = [0, 1, 2]
        steps = 30000
        set = ["eval_every=3000", "eval_episodes=1", "checkpoint_every=10000", "bc.hidden=[8,8]"]
    "#;
    std::fs::write(dir.path().join("plan.toml"), plan).expect("plan");
    let args = ["sweep", "plan.toml", "--parallel", "2"].map(String::from);
    let mut sweep = Watched::start(dir.path(), &args);
    sweep.wait_for("evaluation at step 3000:");
    let (code, err) = sweep.signal_and_wait("TERM");
    assert_eq!(code, Some(143), "{err}");
    let runs = dir.path().join("runs/sweeps/signalled/lineworld-hard/bc");
    for seed in 0..2 {
        let run = runs.join(format!("s{seed}"));
        assert!(!run.join("run.lock").exists(), "{err}");
        assert!(!run.join("summary.json").exists(), "{err}");
        assert!(
            !file_names(&run.join("checkpoints")).is_empty(),
            "s{seed} keeps a checkpoint: {err}"
        );
    }
    assert!(
        !runs.join("s2").exists(),
        "no run starts after the signal: {err}"
    );
    assert!(
        err.contains("2 runs stopped at a checkpoint, 1 not started"),
        "{err}"
    );
    let resume = resume_command(&err);
    assert_eq!(
        resume[1..],
        ["sweep", "runs/sweeps/signalled", "--parallel", "2"],
        "{err}"
    );

    let rerun = run_resume_command(dir.path(), &resume);
    assert_success(&rerun);
    assert_stdout_has(&rerun, "3 runs finished now, 0 finished before, 0 failed");
    assert_stderr_has(&rerun, "[1/3] lineworld-hard / bc / s0 resuming");
}

fn write_h5_with_python(dir: &Path, program: &str) {
    let made = Command::new(venv_python())
        .current_dir(dir)
        .args(["-c", program])
        .output()
        .expect("the venv python runs (scripts/setup.sh makes .venv)");
    assert_success(&made);
}

#[test]
fn datasets_info_counts_true_episodes_and_a_file_without_episode_ends_needs_a_setting() {
    let dir = tempfile::tempdir().unwrap();
    write_h5_with_python(
        dir.path(),
        "import h5py, numpy as np\n\
         rng = np.random.default_rng(0)\n\
         terminals = np.zeros(2000, bool)\n\
         terminals[199::200] = True\n\
         with h5py.File('one_step.hdf5', 'w') as f:\n\
         \x20   f['observations'] = rng.normal(size=(2000, 3)).astype(np.float32)\n\
         \x20   f['next_observations'] = rng.normal(size=(2000, 3)).astype(np.float32)\n\
         \x20   f['actions'] = rng.uniform(-1, 1, size=(2000, 1)).astype(np.float32)\n\
         \x20   f['rewards'] = np.ones(2000, np.float32)\n\
         \x20   f['terminals'] = terminals\n\
         with h5py.File('neither.hdf5', 'w') as f:\n\
         \x20   f['observations'] = np.tile(np.arange(50, dtype=np.float32), 4)[:, None]\n\
         \x20   f['actions'] = np.zeros((200, 1), np.float32)\n\
         \x20   f['rewards'] = np.ones(200, np.float32)\n\
         \x20   f['terminals'] = np.zeros(200, bool)\n",
    );
    let one_step = dir.path().join("one_step.hdf5");
    let one_step = one_step.to_str().unwrap();
    let info = peerrl(&["datasets", "info", one_step]);
    assert_success(&info);
    assert_stdout_has(&info, "episodes: 2000 (10 terminals, 1990 timeouts)");
    assert_stderr_has(
        &info,
        &format!(
            "warning: {one_step}: no 'timeouts' key: 1990 episode ends inferred where \
             next_observations[t] differs from observations[t + 1]"
        ),
    );

    let neither = dir.path().join("neither.hdf5");
    let neither = neither.to_str().unwrap();
    let refused = peerrl(&["datasets", "info", neither]);
    assert_fails_with(&refused, "neither 'timeouts' nor 'next_observations'");
    assert_fails_with(&refused, "transitions across episode boundaries");
    for (setting, episodes) in [
        ("time-limit=50", "episodes: 4 (0 terminals, 4 timeouts)"),
        ("terminals-only", "episodes: 1 (0 terminals, 0 timeouts)"),
    ] {
        let info = peerrl(&["datasets", "info", neither, "--episode-ends", setting]);
        assert_success(&info);
        assert!(stdout(&info).contains(episodes), "{}", stdout(&info));
        assert!(!stderr(&info).contains("warning"), "{}", stderr(&info));
    }
    let usage = peerrl(&[
        "datasets",
        "info",
        neither,
        "--episode-ends",
        "time-limit=0",
    ]);
    assert_eq!(usage.status.code(), Some(2), "a usage error");
    assert_stderr_has(&usage, "`time-limit=0` is not an episode_ends setting");

    let run = dir.path().join("run");
    let train = |extra: &[&str]| {
        let mut args = vec![
            "train",
            "--algo",
            "bc",
            "--dataset",
            neither,
            "--steps",
            "5",
        ];
        args.extend_from_slice(&["--set", "bc.hidden=[8,8]", "--quiet", "--out"]);
        args.push(run.to_str().unwrap());
        args.extend_from_slice(extra);
        peerrl(&args)
    };
    assert_fails_with(&train(&[]), "neither 'timeouts' nor 'next_observations'");
    assert_success(&train(&["--set", "episode_ends=time-limit=50"]));
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        config.contains("episode_ends = \"time-limit=50\"\n"),
        "{config}"
    );
}

#[test]
fn report_sets_runs_of_other_settings_apart_and_refuses_a_seed_counted_twice() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, steps: u32| {
        let out = dir.path().join(name);
        let trained = train_small_with(
            "td3-bc",
            "lineworld-easy",
            &out,
            steps,
            &["--set", "eval_every=50"],
        );
        assert_success(&trained);
        out.to_str().unwrap().to_string()
    };
    let (short, long) = (run("short", 100), run("long", 200));
    let report = peerrl(&["report", &short, &long]);
    assert_success(&report);
    let table = stdout(&report);
    assert_eq!(table.lines().count(), 4, "two rows:\n{table}");
    assert!(
        table.contains("| lineworld-easy | td3-bc (steps=100) | 100 | 1 |"),
        "{table}"
    );
    assert!(
        table.contains("| lineworld-easy | td3-bc (steps=200) | 200 | 1 |"),
        "{table}"
    );
    let halfway = peerrl(&["report", &short, &long, "--at-step", "100"]);
    assert_success(&halfway);
    let table = stdout(&halfway);
    assert!(
        table.contains("| td3-bc (steps=100) | 100 | 1 |")
            && table.contains("| td3-bc (steps=200) | 100 | 1 |"),
        "{table}"
    );

    let again = run("again", 100);
    assert_fails_with(
        &peerrl(&["report", &short, &long, &again]),
        &format!(
            "{short} and {again} are runs of td3-bc on lineworld-easy (steps=100) with the same \
             settings and the same seed 0"
        ),
    );
}

#[test]
fn report_progress_says_where_each_run_stands() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_arg = run.to_str().unwrap();
    assert_success(&train_small("td3-bc", "lineworld-easy", &run, 200));
    let progress = |args: &[&str]| {
        let mut all = vec!["report", "--progress"];
        all.extend_from_slice(args);
        peerrl(&all)
    };
    let row_start = format!("| {run_arg} | td3-bc | lineworld-easy | 0 | 200 | 200 | 200 | ");

    let finished = progress(&[run_arg]);
    assert_success(&finished);
    assert_stdout_has(&finished, &row_start);
    assert_stdout_has(&finished, "| — | finished |");
    assert_stdout_has(
        &finished,
        "left in all, one run after another at these speeds: 0s",
    );

    // Given more steps and held by a live process (this one), it is running with time left.
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    std::fs::write(
        run.join("config.toml"),
        config.replace("steps = 200\n", "steps = 1000\n"),
    )
    .unwrap();
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    std::fs::write(
        run.join("run.lock"),
        format!("{} {}\n", std::process::id(), host.trim()),
    )
    .unwrap();
    let running = progress(&[run_arg]);
    assert_success(&running);
    let row_start = row_start.replace("| 200 | 200 | 200 | ", "| 200 | 1000 | 200 | ");
    assert_stdout_has(&running, &row_start);
    assert_stdout_has(&running, "| running |");
    assert!(
        !stdout(&running).contains("| — | running |"),
        "time left is shown:\n{}",
        stdout(&running)
    );

    std::fs::remove_file(run.join("run.lock")).unwrap();
    let stopped = progress(&[run_arg]);
    assert_success(&stopped);
    assert_stdout_has(
        &stopped,
        &format!("| stopped; `peerrl train --resume {run_arg}` goes on from step 200 |"),
    );

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert_fails_with(&progress(&[empty.to_str().unwrap()]), "config.toml");
}

#[test]
fn eval_save_keeps_the_protocol_evaluation_that_report_counts_and_table_lays_runs_out() {
    let dir = tempfile::tempdir().unwrap();
    let run = |algo: &str, seed: &str| {
        let out = dir.path().join(format!("{algo}-s{seed}"));
        let trained = train_small_with(
            algo,
            "lineworld-easy",
            &out,
            60,
            &[
                "--seed",
                seed,
                "--set",
                "eval_every=30",
                "--set",
                "log_every=30",
                "--checkpoint-every",
                "30",
            ],
        );
        assert_success(&trained);
        out.to_str().unwrap().to_string()
    };
    let runs = [run("td3-bc", "0"), run("td3-bc", "1"), run("pic-td3", "0")];
    let args = |extra: &[&str]| {
        let mut args = vec!["report"];
        args.extend_from_slice(extra);
        args.extend(runs.iter().map(String::as_str));
        peerrl(&args)
    };

    let before = args(&["--eval-episodes", "3"]);
    assert_success(&before);
    assert_eq!(stdout(&before).lines().count(), 2, "no row counted yet");
    assert!(
        stderr(&before).contains(&format!(
            "`peerrl eval {} --episodes 3 --save`): {}",
            runs[0], runs[0]
        )),
        "{}",
        stderr(&before)
    );

    let mut saved_returns = Vec::new();
    for run in &runs {
        let evaluated = peerrl(&["eval", run, "--episodes", "3", "--save"]);
        assert_success(&evaluated);
        let path = Path::new(run).join("evaluations/step_000000060-3-episodes.json");
        assert!(stdout(&evaluated).contains(&format!("saved: {}", path.display())));
        let saved: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(saved["step"], 60);
        assert_eq!(saved["result"]["returns"].as_array().unwrap().len(), 3);
        saved_returns.push(saved["result"]["mean_return"].as_f64().unwrap());
    }
    let after = args(&["--eval-episodes", "3"]);
    assert_success(&after);
    let table = stdout(&after);
    let td3_bc = table
        .lines()
        .find(|l| l.contains("| td3-bc | 60 | 2 |"))
        .unwrap_or_else(|| panic!("{table}"));
    let mean = (saved_returns[0] + saved_returns[1]) / 2.0;
    assert!(
        td3_bc.contains(&format!("| {mean:.2} ± ")),
        "{td3_bc} against {mean}"
    );
    assert!(
        td3_bc.ends_with("| — |"),
        "lineworld has no paper score: {td3_bc}"
    );

    let plots = dir.path().join("plots");
    let laid_out = args(&[
        "--table",
        "--timing",
        "--q",
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert_success(&laid_out);
    let table = stdout(&laid_out);
    assert!(
        table.starts_with("| dataset (score) | td3-bc | pic-td3 |\n"),
        "{table}"
    );
    assert!(table.contains("(2 seeds) |"), "{table}");
    assert!(
        table.contains("| lineworld-easy | pic-td3 | 1 | 60 |"),
        "{table}"
    );
    let q_row = table
        .lines()
        .skip_while(|l| !l.contains("| Q on data actions | Q(s, a*) |"))
        .find(|l| l.starts_with("| lineworld-easy | pic-td3 | 1 | 60 |"))
        .unwrap_or_else(|| panic!("a Q row for pic-td3:\n{table}"));
    assert_eq!(
        q_row.matches(" ± 0.0 |").count(),
        2,
        "Q on data and Q(s, a*) of one run: {q_row}"
    );
    assert!(plots.join("lineworld-easy.png").exists());
    let halfway = args(&["--table", "--q", "--at-step", "30"]);
    assert_success(&halfway);
    let table = stdout(&halfway);
    assert!(
        table.contains("of the evaluation each run logged at step 30; steps: 30\n"),
        "{table}"
    );
    assert!(
        table.contains("| lineworld-easy | td3-bc | 2 | 30 |"),
        "Q at step 30: {table}"
    );
    let untimed = args(&["--table", "--timing", "--at-step", "30"]);
    assert_eq!(untimed.status.code(), Some(2), "a usage error");
    let stray = dir.path().join("not-a-run");
    std::fs::create_dir_all(&stray).unwrap();
    assert_fails_with(
        &peerrl(&["report", "--table", &runs[0], stray.to_str().unwrap()]),
        &format!("{}: No such file", stray.join("config.toml").display()),
    );

    let at_checkpoint: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&runs[0]).join("checkpoints/step_000000060.json"))
            .unwrap(),
    )
    .unwrap();
    let seconds_at_60 = at_checkpoint["resume"]["seconds"].as_f64().unwrap();
    assert!(seconds_at_60 > 0.0);
    let extended = peerrl(&["train", "--resume", &runs[0], "--steps", "90", "--quiet"]);
    assert_success(&extended);
    let seconds = summary(Path::new(&runs[0]))["seconds"].as_f64().unwrap();
    assert!(
        seconds >= seconds_at_60,
        "the resumed run's wall-clock counts the first process too: {seconds} < {seconds_at_60}"
    );
    let stale = args(&["--eval-episodes", "3"]);
    assert_success(&stale);
    assert!(
        stderr(&stale).contains(&format!("): {}", runs[0])),
        "the evaluation saved at step 60 is not the extended run's final one: {}",
        stderr(&stale)
    );

    let elsewhere = peerrl(&["eval", &runs[1], "--save", "--env", "lineworld"]);
    assert_eq!(elsewhere.status.code(), Some(2), "a usage error");
    assert_stderr_has(&elsewhere, "cannot be used with");
}

/// The medium policies shipped in `policies/` (the SAC checkpoints Table 1's datasets come from)
/// load in today's binary, tensor hashes checked, and act as trained policies: 2000 collected
/// transitions of each return far more per episode than a freshly initialised policy's.
#[cfg(feature = "mujoco")]
#[test]
fn shipped_medium_policies_collect_their_datasets() {
    let dir = tempfile::tempdir().unwrap();
    let policies = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies");
    for (task, env) in [
        ("hopper-medium", "Hopper-v5"),
        ("halfcheetah-medium", "HalfCheetah-v5"),
        ("walker2d-medium", "Walker2d-v5"),
    ] {
        let mean_return = |kind: &str| {
            let out = dir.path().join(format!("{task}-{kind}.hdf5"));
            let policy = policies.join(task);
            let mut args = vec![
                "datasets",
                "collect",
                "--env",
                env,
                "--kind",
                kind,
                "--transitions",
                "2000",
                "--out",
                out.to_str().unwrap(),
            ];
            if kind == "medium" {
                args.extend(["--policy", policy.to_str().unwrap()]);
            }
            assert_success(&peerrl(&args));
            let returns = read_dataset(&out).episode_returns();
            returns.iter().sum::<f32>() / returns.len() as f32
        };
        let (medium, random) = (mean_return("medium"), mean_return("random"));
        assert!(
            medium > random + 500.0,
            "{task}: the shipped policy's episodes return {medium}, a fresh policy's {random}"
        );
    }
}
