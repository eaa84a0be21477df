//! Tests of the peer index against brute force and against the rules of §3.1.

use super::*;
use crate::rng;
use rand::Rng as _;
use std::collections::HashSet;
use std::sync::atomic::{AtomicUsize, Ordering};

fn config(k: usize) -> PeerConfig {
    PeerConfig {
        k,
        keep_peer_lists: true,
        ..PeerConfig::default()
    }
}

fn build(observations: &[f32], obs_dim: usize, actions: &[f32], k: usize) -> PeerIndex {
    let act_dim = actions.len() / (observations.len() / obs_dim);
    PeerIndex::build(observations, obs_dim, actions, act_dim, &config(k), &|_| {}).unwrap()
}

fn row(values: &[f32], dim: usize, r: usize) -> &[f32] {
    &values[r * dim..(r + 1) * dim]
}

fn same_vector(a: &[f32], b: &[f32]) -> bool {
    a.iter().zip(b).all(|(x, y)| x == y)
}

fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum()
}

/// `rows` random states of `dim` values with one random action each; about one row in eight
/// repeats an earlier state exactly. With `lattice`, coordinates are small integers, so many
/// states tie at every distance.
fn random_dataset(seed: u64, rows: usize, dim: usize, lattice: bool) -> (Vec<f32>, Vec<f32>) {
    let mut rng = rng::seeded(seed);
    let levels = match dim {
        1 => 50,
        2 => 8,
        _ => 4,
    };
    let mut observations = Vec::with_capacity(rows * dim);
    for r in 0..rows {
        if r > 0 && rng.random_range(0..8) == 0 {
            let earlier = rng.random_range(0..r);
            observations.extend_from_within(earlier * dim..(earlier + 1) * dim);
        } else if lattice {
            observations.extend((0..dim).map(|_| rng.random_range(0..levels) as f32));
        } else {
            observations.extend((0..dim).map(|_| rng.random_range(-3.0f32..3.0)));
        }
    }
    let actions = (0..rows).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    (observations, actions)
}

/// The distinct states of `observations`, found by pairwise comparison.
fn brute_force_distinct_states(observations: &[f32], dim: usize) -> Vec<&[f32]> {
    let mut distinct: Vec<&[f32]> = Vec::new();
    for candidate in observations.chunks(dim) {
        if !distinct.iter().any(|s| same_vector(s, candidate)) {
            distinct.push(candidate);
        }
    }
    distinct
}

/// The distances from `state` to its K nearest other distinct states, by a full scan.
fn brute_force_peer_distances(distinct: &[&[f32]], state: &[f32], k: usize) -> Vec<f64> {
    let mut distances: Vec<f64> = distinct
        .iter()
        .filter(|s| !same_vector(s, state))
        .map(|s| squared_distance(state, s))
        .collect();
    distances.sort_by(f64::total_cmp);
    distances.truncate(k);
    distances
}

#[test]
fn peers_match_brute_force_on_random_data() {
    let cases = [
        (1, 300),
        (2, 300),
        (3, 300),
        (5, 3000),
        (17, 300),
        (19, 300),
        (70, 300),
    ];
    for (seed, (dim, rows)) in cases.into_iter().enumerate() {
        for lattice in [false, true] {
            let (observations, actions) = random_dataset(seed as u64, rows, dim, lattice);
            let k = 7;
            let index = build(&observations, dim, &actions, k);
            let distinct = brute_force_distinct_states(&observations, dim);
            assert_eq!(index.num_distinct_states(), distinct.len());
            for r in 0..index.len() {
                let state = row(&observations, dim, r);
                let mut distances: Vec<f64> = index
                    .peer_groups(index.group_of(r))
                    .unwrap()
                    .iter()
                    .map(|&g| {
                        let peer_row = index.group_rows(g as usize)[0] as usize;
                        squared_distance(state, row(&observations, dim, peer_row))
                    })
                    .collect();
                assert!(
                    distances.windows(2).all(|w| w[0] <= w[1]),
                    "dim {dim}: peers of row {r} are not nearest first: {distances:?}"
                );
                distances.sort_by(f64::total_cmp);
                let expected = brute_force_peer_distances(&distinct, state, k);
                for (got, want) in distances.iter().zip(&expected) {
                    assert!(
                        (got - want).abs() <= 1e-9 * want.max(1.0),
                        "dim {dim}, lattice {lattice}, row {r}: {distances:?} vs {expected:?}"
                    );
                }
                assert_eq!(distances.len(), expected.len());
            }
        }
    }
}

#[test]
fn peers_exclude_self_by_identity() {
    // State [1, 2] is in rows 0, 3 and 6, so its duplicates are its nearest points in the data;
    // [0, 2] and [-0, 2] are one state too.
    let observations = [
        1.0, 2.0, 0.0, 2.0, 5.0, 5.0, 1.0, 2.0, -0.0, 2.0, 1.0, 2.5, 1.0, 2.0, 3.0, 3.0,
    ];
    let actions = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8];
    let index = build(&observations, 2, &actions, 3);
    assert_eq!(index.num_distinct_states(), 5);
    for r in 0..index.len() {
        let group = index.group_of(r);
        let peers = index.peer_groups(group).unwrap();
        assert!(!peers.contains(&(group as u32)), "row {r} is its own peer");
        let unique: HashSet<u32> = peers.iter().copied().collect();
        assert_eq!(unique.len(), peers.len(), "row {r} has a repeated peer");
        for &peer in peers {
            let peer_row = index.group_rows(peer as usize)[0] as usize;
            assert!(
                !same_vector(row(&observations, 2, peer_row), row(&observations, 2, r)),
                "row {r} has a duplicate of itself as a peer"
            );
        }
    }
    // [1, 2]'s nearest other states: [1, 2.5] (0.25), then [0, 2] (1).
    let peers_of_first = index.peer_groups(index.group_of(0)).unwrap();
    assert_eq!(peers_of_first[0] as usize, index.group_of(5));
    assert_eq!(peers_of_first[1] as usize, index.group_of(1));
}

#[test]
fn duplicate_states_share_one_group_and_pool_actions() {
    // Rows 0, 2 and 3 are the same state; row 3 repeats row 0's action.
    let observations = [0.0, 0.0, 4.0, 4.0, 0.0, -0.0, 0.0, 0.0, 9.0, 9.0];
    let actions = [1.0, -1.0, 0.5, 0.5, 0.0, 0.0, 1.0, -1.0, 0.25, 0.25];
    let index = build(&observations, 2, &actions, 1);
    assert_eq!(index.num_distinct_states(), 3);
    assert_eq!(index.group_of(0), 0);
    assert_eq!(index.group_of(2), 0);
    assert_eq!(index.group_of(3), 0);
    assert_eq!(index.group_rows(0), &[0, 2, 3]);
    // Own actions first (rows 0 and 2; row 3 repeats row 0), then the one peer's action.
    assert_eq!(index.candidates(0), &[0, 2, 1]);
    assert_eq!(index.candidates(3), index.candidates(0));
}

#[test]
fn candidates_hold_own_and_peer_actions_without_duplicates() {
    let mut rng = rng::seeded(11);
    let (observations, _) = random_dataset(5, 400, 3, true);
    // Few distinct actions, so groups share many and duplicates must be removed.
    let actions: Vec<f32> = (0..2 * 400)
        .map(|_| rng.random_range(-2..=2) as f32 / 2.0)
        .collect();
    let index = build(&observations, 3, &actions, 4);
    let action = |r: u32| row(&actions, 2, r as usize);
    for r in 0..index.len() {
        let group = index.group_of(r);
        let own: Vec<&[f32]> = index.group_rows(group).iter().map(|&x| action(x)).collect();
        let mut pool = own.clone();
        for &peer in index.peer_groups(group).unwrap() {
            pool.extend(index.group_rows(peer as usize).iter().map(|&x| action(x)));
        }
        let candidates = index.candidates(r);
        for (i, &c) in candidates.iter().enumerate() {
            assert!(
                candidates[..i]
                    .iter()
                    .all(|&d| !same_vector(action(c), action(d))),
                "row {r}: action of row {c} is listed twice"
            );
        }
        let distinct_own = candidates
            .iter()
            .take_while(|&&c| index.group_of(c as usize) == group)
            .count();
        assert!(own.iter().all(|a| {
            candidates[..distinct_own]
                .iter()
                .any(|&c| same_vector(action(c), a))
        }));
        assert!(
            pool.iter()
                .all(|a| candidates.iter().any(|&c| same_vector(action(c), a))),
            "row {r}: an own or peer action is missing"
        );
        assert!(candidates.len() <= pool.len());
    }
    assert!(index.max_candidates_per_state() <= 25);
    assert!(index.mean_candidates_per_state() > 1.0);
}

#[test]
fn candidate_cap_keeps_own_actions_and_is_reproducible() {
    // 12 states on a line; state i has i + 1 rows, all with distinct actions.
    let mut observations = Vec::new();
    let mut actions = Vec::new();
    for state in 0..12 {
        for a in 0..=state {
            observations.push(state as f32);
            actions.push(state as f32 * 100.0 + a as f32);
        }
    }
    let capped = |seed: u64| {
        let config = PeerConfig {
            k: 4,
            max_candidates: 6,
            seed,
            keep_peer_lists: true,
        };
        PeerIndex::build(&observations, 1, &actions, 1, &config, &|_| {}).unwrap()
    };
    let index = capped(3);
    assert_eq!(index.max_candidates_per_state(), 6);
    for r in 0..index.len() {
        let group = index.group_of(r);
        let own = index.group_rows(group);
        let candidates = index.candidates(r);
        assert_eq!(candidates.len(), 6, "row {r}");
        let kept_own = candidates
            .iter()
            .take_while(|&&c| index.group_of(c as usize) == group)
            .count();
        assert_eq!(
            kept_own,
            own.len().min(6),
            "row {r}: own actions not kept first"
        );
        let allowed: HashSet<u32> = index
            .peer_groups(group)
            .unwrap()
            .iter()
            .flat_map(|&p| index.group_rows(p as usize).iter().copied())
            .collect();
        assert!(candidates[kept_own..].iter().all(|c| allowed.contains(c)));
    }
    assert_eq!(capped(3), index);
    assert_ne!(capped(4), index);
}

#[test]
fn too_few_distinct_states_is_a_clear_error() {
    // 5 distinct states in 10 rows.
    let observations: Vec<f32> = (0..10).map(|r| (r % 5) as f32).collect();
    let actions = vec![0.0; 10];
    let err = PeerIndex::build(&observations, 1, &actions, 1, &config(5), &|_| {}).unwrap_err();
    assert_eq!(err, PeerError::TooFewDistinctStates { k: 5, distinct: 5 });
    assert!(
        err.to_string().contains("lower pic.k to at most 4"),
        "{err}"
    );
    assert!(PeerIndex::build(&observations, 1, &actions, 1, &config(4), &|_| {}).is_ok());
}

#[test]
fn zero_k_is_rejected() {
    let observations = [0.0, 1.0, 2.0];
    let actions = [0.0, 0.0, 0.0];
    let err = PeerIndex::build(&observations, 1, &actions, 1, &config(0), &|_| {}).unwrap_err();
    assert_eq!(err, PeerError::ZeroK);
    let no_candidates = PeerConfig {
        max_candidates: 0,
        ..PeerConfig::default()
    };
    assert_eq!(no_candidates.validate(), Err(PeerError::ZeroMaxCandidates));
}

#[test]
fn malformed_input_is_a_clear_error() {
    let build_err = |obs: &[f32], obs_dim, act: &[f32], act_dim| {
        PeerIndex::build(obs, obs_dim, act, act_dim, &config(1), &|_| {}).unwrap_err()
    };
    assert_eq!(build_err(&[], 2, &[], 1), PeerError::EmptyDataset);
    assert_eq!(
        build_err(&[0.0; 4], 0, &[0.0; 4], 1),
        PeerError::ZeroDimension { field: "obs_dim" }
    );
    assert_eq!(
        build_err(&[0.0; 5], 2, &[0.0; 2], 1),
        PeerError::ObservationLength { len: 5, obs_dim: 2 }
    );
    assert_eq!(
        build_err(&[0.0; 4], 2, &[0.0; 3], 1),
        PeerError::ActionLength {
            len: 3,
            rows: 2,
            act_dim: 1
        }
    );
    let err = build_err(&[0.0, 1.0, f32::NAN, 3.0], 2, &[0.0; 2], 1);
    assert!(matches!(
        err,
        PeerError::UnusableObservation {
            row: 1,
            column: 0,
            ..
        }
    ));
    assert!(err.to_string().contains("row 1, column 0"), "{err}");
}

#[test]
fn build_is_deterministic() {
    let (observations, actions) = random_dataset(21, 3000, 6, true);
    let config = PeerConfig {
        k: 10,
        max_candidates: 12,
        seed: 5,
        keep_peer_lists: true,
    };
    let on_threads = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| PeerIndex::build(&observations, 6, &actions, 1, &config, &|_| {}).unwrap())
    };
    let reference = on_threads(1);
    assert_eq!(on_threads(3), reference);
    assert_eq!(on_threads(3), reference);
}

#[test]
fn ties_at_the_kth_distance_keep_the_smaller_groups() {
    // Centre (0, 0) has four neighbours at distance 1; with K = 2 the two with the smallest
    // group numbers (the earliest rows) are its peers.
    let observations = [
        5.0, 5.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 5.0, 6.0,
    ];
    let actions = [0.0; 7];
    let index = build(&observations, 2, &actions, 2);
    assert_eq!(index.peer_groups(index.group_of(2)).unwrap(), &[1, 3]);
}

#[test]
fn lineworld_peers_are_the_neighbouring_cells() {
    // Cells 0..=99, each with a -1 and a +1 transition.
    let observations: Vec<f32> = (0..200).map(|r| (r / 2) as f32).collect();
    let actions: Vec<f32> = (0..200)
        .map(|r| if r % 2 == 0 { -1.0 } else { 1.0 })
        .collect();
    let index = build(&observations, 1, &actions, 2);
    assert_eq!(index.num_distinct_states(), 100);
    let cell = |c: usize| index.group_of(2 * c) as u32;
    assert_eq!(
        index.peer_groups(cell(50) as usize).unwrap(),
        &[cell(49), cell(51)]
    );
    assert_eq!(
        index.peer_groups(cell(0) as usize).unwrap(),
        &[cell(1), cell(2)]
    );
    assert_eq!(
        index.peer_groups(cell(99) as usize).unwrap(),
        &[cell(98), cell(97)]
    );
    // Both actions already appear at the cell itself.
    assert_eq!(index.candidates(100), &[100, 101]);
}

#[test]
fn progress_reports_add_up_to_the_rows() {
    let (observations, actions) = random_dataset(8, 2500, 3, false);
    let reported = AtomicUsize::new(0);
    let calls = AtomicUsize::new(0);
    let progress = |rows: usize| {
        reported.fetch_add(rows, Ordering::Relaxed);
        calls.fetch_add(1, Ordering::Relaxed);
    };
    let index = PeerIndex::build(&observations, 3, &actions, 1, &config(3), &progress).unwrap();
    assert_eq!(reported.load(Ordering::Relaxed), index.len());
    assert!(calls.load(Ordering::Relaxed) > 1);
}

#[test]
fn peer_lists_are_dropped_unless_kept_and_change_nothing_else() {
    let (observations, actions) = random_dataset(11, 500, 3, true);
    let kept = build(&observations, 3, &actions, 4);
    let dropped = PeerIndex::build(
        &observations,
        3,
        &actions,
        actions.len() / 500,
        &PeerConfig {
            k: 4,
            ..PeerConfig::default()
        },
        &|_| {},
    )
    .unwrap();
    assert_eq!(dropped.peer_groups(0), None);
    assert!(kept.peer_groups(0).is_some());
    for r in 0..kept.len() {
        assert_eq!(dropped.candidates(r), kept.candidates(r), "row {r}");
    }
}

#[test]
fn lists_of_more_peers_give_the_index_of_fewer() {
    let (observations, actions) = random_dataset(13, 1500, 4, true);
    let wide = PeerLists::search(&observations, 4, 9, &|_| {}).unwrap();
    for k in [1, 4, 9] {
        let config = PeerConfig {
            k,
            max_candidates: 7,
            seed: 3,
            keep_peer_lists: true,
        };
        let from_lists =
            PeerIndex::from_peer_lists(&observations, 4, &actions, 1, &wide, &config).unwrap();
        let built = PeerIndex::build(&observations, 4, &actions, 1, &config, &|_| {}).unwrap();
        assert_eq!(from_lists, built, "K = {k}");
    }
}

#[test]
fn peer_lists_survive_their_bytes_and_refuse_damaged_ones() {
    let (observations, _) = random_dataset(14, 400, 3, false);
    let lists = PeerLists::search(&observations, 3, 5, &|_| {}).unwrap();
    let bytes = lists.to_bytes();
    assert_eq!(PeerLists::from_bytes(&bytes).unwrap(), lists);

    let refused = |bytes: &[u8], why: &str| {
        let err = PeerLists::from_bytes(bytes).unwrap_err();
        assert!(err.to_string().contains(why), "{err}");
    };
    refused(&bytes[..20], "header");
    refused(&bytes[..bytes.len() - 4], "length");
    let mut other_format = bytes.clone();
    other_format[15] = 2;
    refused(&other_format, "format version");
    let mut own_peer = bytes.clone();
    own_peer[32..36].copy_from_slice(&0u32.to_le_bytes());
    refused(&own_peer, "its own peer");
    let mut out_of_range = bytes;
    out_of_range[36..40].copy_from_slice(&u32::MAX.to_le_bytes());
    refused(&out_of_range, "out of range");
}

#[test]
fn lists_of_other_states_or_too_few_peers_are_refused() {
    let (observations, actions) = random_dataset(15, 600, 3, false);
    let lists = PeerLists::search(&observations, 3, 4, &|_| {}).unwrap();
    let too_many = PeerIndex::from_peer_lists(&observations, 3, &actions, 1, &lists, &config(5));
    assert!(
        too_many
            .unwrap_err()
            .to_string()
            .contains("fewer than pic.k = 5"),
        "lists of 4 peers cannot serve K = 5"
    );
    let fewer = &observations[..300 * 3];
    let err =
        PeerIndex::from_peer_lists(fewer, 3, &actions[..300], 1, &lists, &config(4)).unwrap_err();
    assert!(err.to_string().contains("distinct states"), "{err}");
}
