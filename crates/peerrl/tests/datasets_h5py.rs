//! The dataset readers and writer against h5py: `scripts/make_h5_fixtures.py` writes D4RL and
//! Minari files in their exact layouts (gzip-chunked, h5py booleans, Minari's episode groups)
//! and the transitions a reader must produce, computed with numpy; these tests read the files
//! and compare value by value, check the errors for malformed files, and have h5py read a
//! file peerrl wrote.
//!
//! The script runs with `<workspace>/.venv/bin/python` (made by `scripts/setup.sh`), or the
//! interpreter named by `PEERRL_PYTHON`.

use std::path::{Path, PathBuf};
use std::process::Command;

use peerrl::data::{
    D4rlMetadata, DataError, Dataset, DatasetFormat, DatasetParts, DatasetStats, EpisodeEnds,
    ReadWarning, SimulatorStates, StateColumn, dataset_format, read_d4rl, read_d4rl_metadata,
    read_d4rl_states, read_d4rl_with, read_dataset, read_dataset_metadata, read_dataset_with,
    read_minari, read_minari_metadata, write_d4rl_with_states,
};
use serde_json::Value;

const SCRIPT: &str = "scripts/make_h5_fixtures.py";

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("..")
}

fn python() -> PathBuf {
    let python = std::env::var_os("PEERRL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv").join("bin").join("python"));
    assert!(
        python.exists(),
        "{} does not exist: run scripts/setup.sh to create .venv with h5py and numpy, \
         or set PEERRL_PYTHON to a python that has them",
        python.display()
    );
    python
}

fn run_script(args: &[&std::ffi::OsStr]) -> String {
    let output = Command::new(python())
        .arg(workspace_root().join(SCRIPT))
        .args(args)
        .output()
        .expect("run the fixture script");
    assert!(
        output.status.success(),
        "{SCRIPT} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout).expect("utf-8 output")
}

/// The files h5py wrote, and what the script expects of them.
struct Fixtures {
    dir: tempfile::TempDir,
    expected: Value,
}

impl Fixtures {
    fn write() -> Fixtures {
        let dir = tempfile::tempdir().expect("tempdir");
        run_script(&["write".as_ref(), dir.path().as_os_str()]);
        let text = std::fs::read_to_string(dir.path().join("expected.json")).expect("expected");
        Fixtures {
            expected: serde_json::from_str(&text).expect("expected.json"),
            dir,
        }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn valid(&self, name: &str) -> &Value {
        &self.expected["valid"][name]
    }
}

fn floats(value: &Value) -> Vec<f32> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_f64().expect("number") as f32)
        .collect()
}

fn flags(value: &Value) -> Vec<bool> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_bool().expect("bool"))
        .collect()
}

/// float64 values sent as their bit patterns, so no JSON float parsing can round them.
fn doubles(bits: &Value) -> Vec<f64> {
    bits.as_array()
        .expect("array")
        .iter()
        .map(|v| f64::from_bits(v.as_u64().expect("bit pattern")))
        .collect()
}

fn count(value: &Value) -> usize {
    value.as_u64().expect("count") as usize
}

/// Requires `dataset` to hold exactly the transitions of `expected`.
fn assert_transitions(name: &str, dataset: &Dataset, expected: &Value) {
    assert_eq!(
        dataset.obs_dim(),
        count(&expected["obs_dim"]),
        "{name} obs_dim"
    );
    assert_eq!(
        dataset.act_dim(),
        count(&expected["act_dim"]),
        "{name} act_dim"
    );
    let rewards = floats(&expected["rewards"]);
    assert_eq!(dataset.len(), rewards.len(), "{name} transitions");
    assert_eq!(dataset.rewards(), rewards, "{name} rewards");
    assert_eq!(
        dataset.observations(),
        floats(&expected["observations"]),
        "{name} observations"
    );
    assert_eq!(
        dataset.actions(),
        floats(&expected["actions"]),
        "{name} actions"
    );
    assert_eq!(
        dataset.next_observations(),
        floats(&expected["next_observations"]),
        "{name} next_observations"
    );
    assert_eq!(
        dataset.terminals(),
        flags(&expected["terminals"]),
        "{name} terminals"
    );
    assert_eq!(
        dataset.timeouts(),
        flags(&expected["timeouts"]),
        "{name} timeouts"
    );
}

/// The leaves of a nested JSON array, in row-major order.
fn flat(value: &Value) -> Vec<Value> {
    match value {
        Value::Array(items) => items.iter().flat_map(flat).collect(),
        other => vec![other.clone()],
    }
}

fn assert_close(found: f64, expected: &Value, what: &str) {
    let expected = expected.as_f64().expect("number");
    assert!(
        (found - expected).abs() <= 1e-9 * expected.abs().max(1.0),
        "{what}: {found} vs numpy's {expected}"
    );
}

/// The setting a fixture with neither `timeouts` nor `next_observations` is read with.
fn episode_ends_for(name: &str) -> Option<EpisodeEnds> {
    (name == "d4rl_no_timeouts.hdf5").then_some(EpisodeEnds::TerminalsOnly)
}

#[test]
fn d4rl_files_from_h5py_read_value_by_value() {
    let fixtures = Fixtures::write();
    for name in [
        "d4rl_next_obs.hdf5",
        "d4rl_no_next_obs.hdf5",
        "d4rl_no_timeouts.hdf5",
        "d4rl_next_obs_no_timeouts.hdf5",
    ] {
        let read = read_d4rl_with(&fixtures.path(name), episode_ends_for(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_transitions(name, &read.dataset, fixtures.valid(name));
    }
}

#[test]
fn without_timeouts_episode_ends_are_inferred_as_numpy_finds_them_and_reported() {
    let fixtures = Fixtures::write();
    let name = "d4rl_next_obs_no_timeouts.hdf5";
    let expected = fixtures.valid(name);
    let read = read_dataset_with(&fixtures.path(name), None).unwrap();
    let inferred = count(&expected["inferred_episode_ends"]);
    assert_eq!(inferred, 4);
    assert_eq!(
        read.warnings,
        [ReadWarning::InferredEpisodeEnds { count: inferred }]
    );
    assert_eq!(DatasetStats::of(&read.dataset).episodes, 7);
}

#[test]
fn a_file_with_neither_timeouts_nor_next_observations_is_refused_without_a_setting() {
    let fixtures = Fixtures::write();
    let path = fixtures.path("d4rl_no_timeouts.hdf5");
    let error = read_dataset(&path).unwrap_err();
    assert!(
        matches!(&error, DataError::NoEpisodeEnds { path: at } if *at == path),
        "{error:?}"
    );
    let limited = read_d4rl_with(&path, Some(EpisodeEnds::TimeLimit(5))).unwrap();
    assert!(limited.warnings.is_empty());
    let stats = DatasetStats::of(&limited.dataset);
    assert_eq!(
        (stats.terminals, stats.timeouts, stats.episodes),
        (2, 2, 5),
        "rows 0-4 end in a terminal, 5-9 and 12-16 at the limit, 10-11 in a terminal; 17-18 \
         are left once the last row (a terminal, with no successor) is dropped"
    );
}

#[test]
fn without_next_observations_timeout_rows_and_the_last_row_are_dropped() {
    let fixtures = Fixtures::write();
    let name = "d4rl_no_next_obs.hdf5";
    let expected = fixtures.valid(name);
    let dataset = read_d4rl(&fixtures.path(name)).unwrap();
    // Four timeout rows (one of them also terminal) and the last row are not transitions.
    assert_eq!(count(&expected["file_rows"]), 45);
    assert_eq!(dataset.len(), 45 - 4 - 1);
    let stats = DatasetStats::of(&dataset);
    assert_eq!((stats.terminals, stats.timeouts, stats.episodes), (2, 3, 6));
    assert_transitions(name, &dataset, expected);
}

#[test]
fn minari_datasets_from_h5py_read_value_by_value() {
    let fixtures = Fixtures::write();
    let directory = fixtures.path("minari_flat");
    let main_file = directory.join("data").join("main_data.hdf5");
    for path in [&directory, &main_file] {
        let dataset = read_minari(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_transitions("minari_flat", &dataset, fixtures.valid("minari_flat"));
    }
    let name = "minari_dict.hdf5";
    let dataset = read_minari(&fixtures.path(name)).unwrap();
    assert_eq!(
        dataset.obs_dim(),
        2 + 3 + 2,
        "achieved_goal, observation, desired_goal"
    );
    assert_transitions(name, &dataset, fixtures.valid(name));
}

/// AntMaze and Adroit files in the layouts D4RL and Minari publish them: read value by value,
/// named to their evaluation environments, and (D4RL's) of those environments' sizes. Minari's
/// AntMaze observations carry the goal as well (31 values), which D4RL's 29-value evaluation
/// task does not observe.
#[test]
fn ant_maze_and_adroit_files_read_in_their_published_layouts() {
    let fixtures = Fixtures::write();
    for (name, dataset_name, env, obs_dim, act_dim) in [
        (
            "d4rl_antmaze_umaze.hdf5",
            "antmaze-umaze-v2",
            "antmaze-umaze",
            29,
            8,
        ),
        (
            "d4rl_pen_human.hdf5",
            "pen-human-v1",
            "AdroitHandPen-v1",
            45,
            24,
        ),
        (
            "minari_antmaze",
            "D4RL/antmaze/umaze-v1",
            "antmaze-umaze",
            2 + 27 + 2,
            8,
        ),
        (
            "minari_pen",
            "D4RL/pen/human-v2",
            "AdroitHandPen-v1",
            45,
            24,
        ),
    ] {
        let dataset = read_dataset(&fixtures.path(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            (dataset.obs_dim(), dataset.act_dim()),
            (obs_dim, act_dim),
            "{name}"
        );
        assert_transitions(name, &dataset, fixtures.valid(name));
        assert_eq!(
            peerrl::envs::env_for_dataset(dataset_name),
            Ok(env),
            "{name}"
        );
        if name.starts_with("d4rl") {
            let states = read_d4rl_states(&fixtures.path(name))
                .unwrap()
                .expect("infos");
            let extras: Vec<&str> = states.extras.iter().map(|c| c.name.as_str()).collect();
            let expected: &[&str] = if name.contains("antmaze") {
                &["goal"]
            } else {
                &["desired_orien"]
            };
            assert_eq!(extras, expected, "{name}: the infos beside qpos and qvel");
        }
        #[cfg(feature = "mujoco")]
        if name.starts_with("d4rl") {
            let made = peerrl::envs::make_env(env).unwrap();
            assert_eq!(
                (made.obs_dim(), made.act_dim()),
                (obs_dim, act_dim),
                "{env}"
            );
        }
    }
}

/// A file a few kilobytes long whose `infos/goal` declares 8 × 10^9 float64 values (an
/// unwritten chunked dataset) is refused before anything is allocated for it.
#[test]
fn a_state_column_declaring_more_than_the_file_holds_is_refused() {
    let fixtures = Fixtures::write();
    let path = fixtures.path("huge_infos.hdf5");
    assert!(std::fs::metadata(&path).unwrap().len() < 100_000);
    assert_eq!(read_d4rl(&path).unwrap().len(), 8);
    let message = read_d4rl_states(&path).unwrap_err().to_string();
    assert!(
        message.contains("infos/goal") && message.contains("declares"),
        "{message}"
    );
}

#[test]
fn read_dataset_finds_each_layout() {
    let fixtures = Fixtures::write();
    for (name, format) in [
        ("d4rl_next_obs.hdf5", DatasetFormat::D4rl),
        ("d4rl_no_next_obs.hdf5", DatasetFormat::D4rl),
        ("minari_flat", DatasetFormat::Minari),
        ("minari_flat/data/main_data.hdf5", DatasetFormat::Minari),
        ("minari_dict.hdf5", DatasetFormat::Minari),
    ] {
        let path = fixtures.path(name);
        assert_eq!(dataset_format(&path).unwrap(), format, "{name}");
        let entry = name.split('/').next().unwrap_or(name);
        assert_transitions(name, &read_dataset(&path).unwrap(), fixtures.valid(entry));
    }
}

#[test]
fn stats_match_numpy() {
    let fixtures = Fixtures::write();
    for name in [
        "d4rl_next_obs.hdf5",
        "d4rl_no_next_obs.hdf5",
        "d4rl_no_timeouts.hdf5",
        "d4rl_next_obs_no_timeouts.hdf5",
        "minari_flat",
        "minari_dict.hdf5",
    ] {
        let read = read_dataset_with(&fixtures.path(name), episode_ends_for(name)).unwrap();
        let stats = DatasetStats::of(&read.dataset);
        let expected = &fixtures.valid(name)["stats"];
        assert_eq!(stats.episodes, count(&expected["episodes"]), "{name}");
        assert_eq!(stats.terminals, count(&expected["terminals"]), "{name}");
        assert_eq!(stats.timeouts, count(&expected["timeouts"]), "{name}");
        assert_close(stats.episode_returns.mean, &expected["return_mean"], name);
        assert_close(stats.episode_returns.std, &expected["return_std"], name);
        assert_close(stats.episode_returns.min, &expected["return_min"], name);
        assert_close(stats.episode_returns.max, &expected["return_max"], name);
        assert_close(stats.episode_lengths.mean, &expected["length_mean"], name);
        assert_close(stats.rewards.min, &expected["reward_min"], name);
        assert_close(stats.rewards.max, &expected["reward_max"], name);
        assert_close(stats.rewards.mean, &expected["reward_mean"], name);
        assert_close(stats.action_min.into(), &expected["action_min"], name);
        assert_close(stats.action_max.into(), &expected["action_max"], name);
    }
}

#[test]
fn metadata_and_states_of_h5py_files_are_read() {
    let fixtures = Fixtures::write();
    let d4rl = fixtures.path("d4rl_next_obs.hdf5");
    let expected = fixtures.valid("d4rl_next_obs.hdf5");
    let metadata = read_d4rl_metadata(&d4rl).unwrap();
    assert_eq!(metadata.env_name.as_deref(), Some("hopper-fixture-v0"));
    let entries: serde_json::Map<String, Value> = metadata
        .attributes
        .iter()
        .map(|(k, v)| (k.clone(), Value::String(v.clone())))
        .collect();
    assert_eq!(
        Value::Object(entries),
        expected["metadata"],
        "array entries skipped"
    );
    let states = read_d4rl_states(&d4rl).unwrap().expect("infos");
    let expected_states = &expected["states"];
    assert_eq!((states.nq, states.nv), (4, 3));
    assert_eq!(states.qpos, doubles(&expected_states["qpos_bits"]));
    assert_eq!(states.qvel, doubles(&expected_states["qvel_bits"]));

    let flat = read_minari_metadata(&fixtures.path("minari_flat")).unwrap();
    assert_eq!(flat.env_name.as_deref(), Some("Hopper-v5"));
    assert_eq!(flat.dataset_id.as_deref(), Some("fixture/flat-v0"));
    assert_eq!(
        flat.attributes["total_steps"],
        fixtures.valid("minari_flat")["total_steps"].to_string()
    );
    let dict = read_dataset_metadata(&fixtures.path("minari_dict.hdf5")).unwrap();
    assert_eq!(dict.format, DatasetFormat::Minari);
    assert_eq!(dict.env_name.as_deref(), Some("AntMaze_UMaze-v4"));
    assert_eq!(dict.attributes["dataset_id"], "fixture/dict-v0");
    assert_eq!(dict.attributes["total_episodes"], "3");
}

#[test]
fn malformed_files_are_errors_naming_the_file_and_key() {
    let fixtures = Fixtures::write();
    let malformed = fixtures.expected["malformed"]
        .as_object()
        .expect("malformed");
    assert_eq!(malformed.len(), 10);
    for (name, expected) in malformed {
        let path = fixtures.path(name);
        let error = read_dataset(&path).expect_err(name);
        let message = error.to_string();
        assert!(
            message.starts_with(&path.display().to_string()),
            "{name}: {message}"
        );
        let fragment = expected["message"].as_str().expect("message");
        assert!(
            message.contains(fragment),
            "{name}: `{message}` lacks `{fragment}`"
        );
        let key = match &error {
            DataError::MissingKey { key, .. }
            | DataError::WrongDtype { key, .. }
            | DataError::KeyShapeMismatch { key, .. }
            | DataError::NonFiniteInFile { key, .. }
            | DataError::ActionOutOfBoundsInFile { key, .. }
            | DataError::ObservationCount { key, .. } => Some(key.as_str()),
            DataError::UnknownLayout { .. } => None,
            DataError::InvalidFile { source, .. } if matches!(**source, DataError::Empty) => None,
            other => panic!("{name}: unexpected error {other:?}"),
        };
        assert_eq!(key, expected["key"].as_str(), "{name}");
    }
}

#[test]
fn truncated_h5py_files_are_errors_not_panics() {
    let fixtures = Fixtures::write();
    let bytes = std::fs::read(fixtures.path("d4rl_next_obs.hdf5")).unwrap();
    for fraction in [0.05, 0.25, 0.5] {
        let path = fixtures.path(&format!("truncated_{fraction}.hdf5"));
        std::fs::write(&path, &bytes[..(bytes.len() as f64 * fraction) as usize]).unwrap();
        assert!(read_dataset(&path).is_err(), "truncated at {fraction}");
    }
}

#[test]
fn written_d4rl_file_is_read_by_h5py_in_the_d4rl_layout() {
    let rows = 70;
    let (obs_dim, act_dim, nq, nv) = (3, 2, 4, 3);
    let dataset = Dataset::new(DatasetParts {
        obs_dim,
        act_dim,
        observations: (0..rows * obs_dim)
            .map(|v| (v as f32 * 0.7).sin() * 9.0)
            .collect(),
        actions: (0..rows * act_dim)
            .map(|v| (v as f32 * 0.3).cos())
            .collect(),
        rewards: (0..rows).map(|i| i as f32 * 0.125 - 2.0).collect(),
        next_observations: (0..rows * obs_dim).map(|v| v as f32 / 3.0).collect(),
        terminals: (0..rows).map(|i| i % 23 == 22).collect(),
        timeouts: (0..rows).map(|i| i % 30 == 29).collect(),
    })
    .unwrap();
    let states = SimulatorStates {
        nq,
        nv,
        qpos: (0..rows * nq).map(|v| (v as f64).sqrt() / 3.0).collect(),
        qvel: (0..rows * nv).map(|v| -(v as f64) * 1e-3).collect(),
        extras: vec![StateColumn {
            name: "desired_orien".into(),
            width: 4,
            values: (0..rows * 4).map(|v| (v as f64 * 0.1).cos()).collect(),
        }],
    };
    let mut metadata =
        D4rlMetadata::collected("Hopper-v5", "expert", 11, Some("runs/sac/step_1000000"));
    metadata.attributes.insert("algorithm".into(), "SAC".into());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hopper-expert.hdf5");
    write_d4rl_with_states(&dataset, Some(&states), &path, &metadata).unwrap();

    let dump: Value =
        serde_json::from_str(&run_script(&["dump".as_ref(), path.as_os_str()])).expect("dump JSON");
    let root = &dump["datasets"];
    for (key, dtype, shape) in [
        ("observations", "float32", vec![rows, obs_dim]),
        ("actions", "float32", vec![rows, act_dim]),
        ("rewards", "float32", vec![rows]),
        ("next_observations", "float32", vec![rows, obs_dim]),
        ("terminals", "bool", vec![rows]),
        ("timeouts", "bool", vec![rows]),
    ] {
        assert_eq!(root[key]["dtype"], dtype, "{key}");
        assert_eq!(root[key]["shape"], serde_json::json!(shape), "{key}");
        assert_eq!(root[key]["compression"], "gzip", "{key}");
        assert!(root[key]["chunks"].is_array(), "{key} is chunked");
    }
    let as_f32 = |key: &str| -> Vec<f32> {
        flat(&root[key]["value"])
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect()
    };
    assert_eq!(as_f32("observations"), dataset.observations());
    assert_eq!(as_f32("actions"), dataset.actions());
    assert_eq!(as_f32("rewards"), dataset.rewards());
    assert_eq!(as_f32("next_observations"), dataset.next_observations());
    assert_eq!(
        root["terminals"]["value"],
        serde_json::json!(dataset.terminals())
    );
    assert_eq!(
        root["timeouts"]["value"],
        serde_json::json!(dataset.timeouts())
    );

    let infos = &dump["groups"]["infos"]["datasets"];
    for (key, values, width) in [
        ("qpos", &states.qpos, nq),
        ("qvel", &states.qvel, nv),
        ("desired_orien", &states.extras[0].values, 4),
    ] {
        assert_eq!(infos[key]["dtype"], "float64", "{key}");
        assert_eq!(infos[key]["shape"], serde_json::json!([rows, width]));
        assert_eq!(&doubles(&infos[key]["bits"]), values, "infos/{key}");
    }

    let entries = &dump["groups"]["metadata"];
    let scalar = |group: &Value, key: &str| -> Value {
        assert_eq!(
            group["datasets"][key]["shape"],
            serde_json::json!([]),
            "{key}"
        );
        group["datasets"][key]["value"].clone()
    };
    assert_eq!(scalar(entries, "env_name"), "Hopper-v5");
    assert_eq!(scalar(entries, "algorithm"), "SAC");
    assert_eq!(scalar(entries, "kind"), "expert");
    assert_eq!(scalar(entries, "seed"), 11);
    assert_eq!(scalar(entries, "peerrl_version"), env!("CARGO_PKG_VERSION"));
    assert_eq!(
        scalar(&entries["groups"]["policy"], "checkpoint"),
        "runs/sac/step_1000000"
    );
    assert_eq!(read_d4rl_metadata(&path).unwrap(), metadata);
    assert_eq!(read_d4rl_states(&path).unwrap(), Some(states));
}
