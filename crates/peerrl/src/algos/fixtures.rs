//! Test fixtures of the algorithms' unit tests: a small random dataset, PIC candidates over it,
//! batches of its rows, and a finite-difference check of a gradient.

use std::sync::Arc;

use rand::Rng as _;

use super::pic::CandidateActions;
use crate::data::Batch;
use crate::peers::{PeerConfig, PeerIndex};

/// `rows` random rows as (observations, actions): states uniform in [−1, 1), actions in
/// [−action_bound, action_bound), all states drawn before the actions.
pub(crate) fn random_rows(
    rows: usize,
    obs_dim: usize,
    act_dim: usize,
    action_bound: f32,
    seed: u64,
) -> (Vec<f32>, Vec<f32>) {
    let mut rng = crate::rng::seeded(seed);
    let obs = (0..rows * obs_dim)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let act = (0..rows * act_dim)
        .map(|_| rng.random_range(-action_bound..action_bound))
        .collect();
    (obs, act)
}

/// PIC's candidates over the dataset `(obs, act)` with `k` peers.
pub(crate) fn candidates(
    (obs, act): &(Vec<f32>, Vec<f32>),
    obs_dim: usize,
    act_dim: usize,
    k: usize,
) -> Arc<CandidateActions> {
    let config = PeerConfig {
        k,
        ..PeerConfig::default()
    };
    let index = PeerIndex::build(obs, obs_dim, act, act_dim, &config, &|_| {}).expect("index");
    Arc::new(CandidateActions::new(index, act.clone(), act_dim))
}

/// The batch of dataset rows `rows` of `(obs, act)`: each next-state value is `next` of the
/// state's, row `r` earns `reward(r)`, and every fifth row is terminal.
pub(crate) fn batch_of_rows(
    (obs, act): &(Vec<f32>, Vec<f32>),
    obs_dim: usize,
    act_dim: usize,
    rows: &[usize],
    next: fn(f32) -> f32,
    reward: fn(usize) -> f32,
) -> Batch {
    let mut batch = Batch::new(rows.len(), obs_dim, act_dim);
    batch.indices = rows.to_vec();
    batch.observations = rows
        .iter()
        .flat_map(|&r| obs[r * obs_dim..(r + 1) * obs_dim].to_vec())
        .collect();
    batch.actions = rows
        .iter()
        .flat_map(|&r| act[r * act_dim..(r + 1) * act_dim].to_vec())
        .collect();
    batch.next_observations = batch.observations.iter().map(|&x| next(x)).collect();
    batch.rewards = rows.iter().map(|&r| reward(r)).collect();
    batch.not_done = rows
        .iter()
        .map(|&r| if r % 5 == 0 { 0.0 } else { 1.0 })
        .collect();
    batch
}

/// Central differences of `loss` at `params`, every `stride`-th parameter, against
/// `analytic`. A parameter whose one-sided differences disagree sits within `eps` of a
/// ReLU kink, where no derivative exists to compare; it is skipped, and at most a tenth
/// may be.
pub(crate) fn assert_matches_finite_differences(
    params: &[f32],
    analytic: &[f32],
    stride: usize,
    mut loss: impl FnMut(&[f32]) -> f64,
    what: &str,
) {
    let eps = 1e-3f32;
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 + 3e-2 * b.abs();
    let centre = loss(params);
    let (mut checked, mut kinks) = (0, 0);
    for i in (0..params.len()).step_by(stride) {
        let mut plus = params.to_vec();
        let mut minus = params.to_vec();
        plus[i] += eps;
        minus[i] -= eps;
        let (up, down) = (loss(&plus), loss(&minus));
        let h = f64::from(eps);
        if !close((up - centre) / h, (centre - down) / h) {
            kinks += 1;
            continue;
        }
        let numeric = (up - down) / (2.0 * h);
        let analytic = f64::from(analytic[i]);
        assert!(
            close(numeric, analytic),
            "{what} parameter {i}: numeric {numeric}, analytic {analytic}"
        );
        checked += 1;
    }
    assert!(
        checked >= 10 && kinks * 10 <= checked + kinks,
        "{what}: {checked} parameters checked, {kinks} skipped at kinks"
    );
}
