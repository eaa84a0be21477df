//! The Peer-Influenced Constraint (PIC), shared by every algorithm that uses it.
//!
//! Paper: "Efficient Offline Reinforcement Learning via Peer-Influenced Constraint" (§3.1,
//! Definition 1, Eq. 5–7; Algorithm 1 and 2). For a batch state s the candidate set A' holds the
//! dataset actions of s and of its K nearest peer states (precomputed by [`PeerIndex`]); the
//! constraint target is
//!
//! a* = argmax_{a ∈ A'} min_i Q_θi(s, a)            (Eq. 6 with two critics, Eq. 11 with N)
//!
//! chosen without gradient, and the actor is pulled toward it by δ · E_s ‖π_φ(s) − a*‖ (Eq. 5,
//! the PIC distance, used in Eq. 9 and Eq. 10).
//!
//! PIC is a plug-in: this module knows nothing about the critic's architecture. The caller
//! passes a closure that evaluates min over its critics on a block of `[s, a]` rows, so TD3's
//! two critics, an N-member ensemble and IQL's twin Q all use the same code. Differences from the
//! paper: ties in the argmax go to the earliest candidate, and the candidate lists put the state's
//! own actions first, so a tie prefers the state's own behaviour action; the `squared` distance is
//! an ablation the paper does not run.

use std::sync::RwLock;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::peers::{MetricConfig, PeerIndex, PeerMetric};
use crate::rng::Rng;

/// Writes min over the critics of Q for `n` rows `[s, a]` (`inputs`) into `out[..n]`.
pub type MinQ<'a> = dyn FnMut(&[f32], usize, &mut [f32]) + 'a;

/// Which distance the PIC term measures between π(s) and a*.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PicDistance {
    /// ‖π(s) − a*‖, the Euclidean norm of Eq. 5.
    #[default]
    L2,
    /// ‖π(s) − a*‖², an ablation shaped like TD3+BC's behaviour-cloning term.
    Squared,
}

/// How the critics score a candidate when a* is chosen. The paper's method takes the minimum
/// (Eq. 6, Eq. 11); its Fig. 15 compares the other two on hopper-medium.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CriticAggregation {
    /// min over every critic.
    #[default]
    Min,
    /// min over two critics drawn anew (without replacement) each time a* is chosen; all of
    /// them when there are at most two.
    RandomDoubleQ,
    /// The mean over every critic.
    Mean,
}

impl CriticAggregation {
    /// The critics that score candidates this time, into `chosen`. Only `RandomDoubleQ` with
    /// more than two critics draws from `rng`, so the other rules leave a run's random stream
    /// as it was.
    pub fn scoring_critics(self, num_critics: usize, rng: &mut Rng, chosen: &mut Vec<usize>) {
        chosen.clear();
        if self == CriticAggregation::RandomDoubleQ && num_critics > 2 {
            let first = rng.random_range(0..num_critics);
            let mut second = rng.random_range(0..num_critics - 1);
            if second >= first {
                second += 1;
            }
            chosen.extend([first, second]);
        } else {
            chosen.extend(0..num_critics);
        }
    }

    /// Scores `out.len()` rows over the critics `chosen`, `critic(i)` being critic i's values
    /// of the rows. The minimum passes a NaN through, so a diverged critic cannot hide behind
    /// the others.
    pub fn aggregate<'a>(
        self,
        chosen: &[usize],
        critic: impl Fn(usize) -> &'a [f32],
        out: &mut [f32],
    ) {
        let n = out.len();
        let (&first, rest) = chosen.split_first().expect("at least one critic scores");
        out.copy_from_slice(&critic(first)[..n]);
        match self {
            CriticAggregation::Min | CriticAggregation::RandomDoubleQ => {
                for &i in rest {
                    for (o, &v) in out.iter_mut().zip(critic(i)) {
                        if v < *o || v.is_nan() {
                            *o = v;
                        }
                    }
                }
            }
            CriticAggregation::Mean => {
                let mut sums: Vec<f64> = out.iter().map(|&v| f64::from(v)).collect();
                for &i in rest {
                    for (sum, &v) in sums.iter_mut().zip(critic(i)) {
                        *sum += f64::from(v);
                    }
                }
                let count = chosen.len() as f64;
                for (o, sum) in out.iter_mut().zip(sums) {
                    *o = (sum / count) as f32;
                }
            }
        }
    }
}

/// Puts every one of `num_critics` critics into the scoring set `chosen` and returns the set it
/// held, for a selection outside the update (a probe of a*) that must neither draw from the
/// run's random stream nor depend on the last draw; the caller puts the returned set back.
pub fn every_critic_scoring(chosen: &mut Vec<usize>, num_critics: usize) -> Vec<usize> {
    std::mem::replace(chosen, (0..num_critics).collect())
}

/// The knobs of the Peer-Influenced Constraint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PicConfig {
    /// δ, the PIC strength weighting E‖π(s) − a*‖ in the actor loss (Eq. 9, 10; Table 5).
    pub delta: f32,
    /// K, the number of peer states whose actions join the candidate set (Eq. 7; Table 5).
    pub k: usize,
    /// Largest candidate set |A'| kept per state; larger sets are sampled reproducibly, keeping
    /// the state's own actions first. The paper sets no cap; this bounds memory on datasets whose
    /// states repeat many times with many distinct actions.
    pub max_candidates: usize,
    /// Distance between π(s) and a* (Eq. 5 uses the Euclidean norm).
    pub distance: PicDistance,
    /// How the critics score candidates for a* (`min`, as the paper; `random_double_q`,
    /// `mean`: Fig. 15).
    pub aggregation: CriticAggregation,
    /// The state space the peer search measures distances in: `raw` (the paper's method),
    /// `norm`, `pca` or `embed` (Table 8).
    pub metric: PeerMetric,
    /// `pca`: the share of the standardised states' variance the kept components explain.
    pub pca_variance: f64,
    /// `embed`: the width of the learned code.
    pub embed_dim: usize,
    /// `embed`: the width of the autoencoder's hidden layers.
    pub embed_hidden: usize,
    /// `embed`: Adam steps (batch 256, learning rate 1e-3) the autoencoder trains for before the
    /// index is built.
    pub embed_steps: usize,
}

impl PicConfig {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), super::AlgoError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(super::AlgoError::InvalidConfig { field, value, rule })
        };
        if !(self.delta >= 0.0 && self.delta.is_finite()) {
            return bad("pic.delta", self.delta.to_string(), ">= 0");
        }
        if self.k == 0 {
            return bad("pic.k", "0".into(), ">= 1");
        }
        if self.max_candidates == 0 {
            return bad("pic.max_candidates", "0".into(), ">= 1");
        }
        if !(self.pca_variance > 0.0 && self.pca_variance <= 1.0) {
            return bad(
                "pic.pca_variance",
                self.pca_variance.to_string(),
                "in (0, 1]",
            );
        }
        if self.embed_dim == 0 || self.embed_hidden == 0 {
            return bad(
                "pic.embed_dim",
                self.embed_dim.to_string(),
                ">= 1, as embed_hidden",
            );
        }
        Ok(())
    }
}

impl Default for PicConfig {
    fn default() -> Self {
        Self {
            delta: 1.0,
            k: 10,
            max_candidates: 64,
            distance: PicDistance::L2,
            aggregation: CriticAggregation::Min,
            metric: PeerMetric::Raw,
            pca_variance: 0.99,
            embed_dim: 64,
            embed_hidden: 256,
            embed_steps: 5_000,
        }
    }
}

impl PicConfig {
    /// The peer metric's settings for building the index of a run with `seed`.
    pub fn metric_config(&self, seed: u64) -> MetricConfig {
        MetricConfig {
            metric: self.metric,
            pca_variance: self.pca_variance,
            embed_dim: self.embed_dim,
            embed_hidden: self.embed_hidden,
            embed_steps: self.embed_steps,
            seed,
            ..MetricConfig::default()
        }
    }
}

/// The dataset side of PIC: the peer index and the dataset actions its candidate rows point to,
/// and, while fine-tuning online, the rows added after the dataset's.
///
/// An online row (numbered from `index.len()` on, in the order added) has no peers of its own:
/// its candidates are its own action followed by the candidate set of the dataset state nearest
/// to it (that state's own actions and its K peers'), the row it is *anchored* to.
#[derive(Debug)]
pub struct CandidateActions {
    index: PeerIndex,
    actions: Vec<f32>,
    act_dim: usize,
    online: RwLock<OnlineRows>,
}

/// The rows added online: their actions and the dataset row each is anchored to.
#[derive(Debug, Default)]
struct OnlineRows {
    actions: Vec<f32>,
    anchors: Vec<u32>,
}

impl CandidateActions {
    /// Pairs a peer index with the dataset actions (row-major `[rows, act_dim]`) it was built on.
    ///
    /// # Panics
    /// If `actions` does not hold `index.len()` rows of `act_dim` values.
    pub fn new(index: PeerIndex, actions: Vec<f32>, act_dim: usize) -> Self {
        assert_eq!(
            actions.len(),
            index.len() * act_dim,
            "candidate actions must cover every row of the peer index"
        );
        Self {
            index,
            actions,
            act_dim,
            online: RwLock::new(OnlineRows::default()),
        }
    }

    /// The peer index.
    pub fn index(&self) -> &PeerIndex {
        &self.index
    }

    /// The action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The dataset action of `row`.
    pub fn action(&self, row: usize) -> &[f32] {
        &self.actions[row * self.act_dim..(row + 1) * self.act_dim]
    }

    /// Adds the next online row: its action and the dataset row nearest to its state.
    ///
    /// # Panics
    /// If `action` is not `act_dim` long or `anchor` is not a dataset row.
    pub fn push_online(&self, action: &[f32], anchor: usize) {
        assert_eq!(action.len(), self.act_dim, "online action length");
        assert!(
            anchor < self.index.len(),
            "anchor {anchor} is not a dataset row"
        );
        let mut online = self.online.write().unwrap_or_else(|p| p.into_inner());
        online.actions.extend_from_slice(action);
        online.anchors.push(anchor as u32);
    }

    /// The dataset row each online row is anchored to, in the order they were added: with the
    /// online actions, what [`push_online`](Self::push_online) needs to rebuild them.
    pub fn online_anchors(&self) -> Vec<u32> {
        self.online
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .anchors
            .clone()
    }

    /// Rows added online so far.
    pub fn online_rows(&self) -> usize {
        self.online
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .anchors
            .len()
    }
}

/// Buffers for [`best_candidates`], reused across steps.
#[derive(Clone, Debug, Default)]
pub struct PicWorkspace {
    /// `[total candidates, obs_dim + act_dim]` rows `[s_b, a_c]`.
    inputs: Vec<f32>,
    /// min over critics for every candidate row.
    q_min: Vec<f32>,
    /// The dataset row of every candidate.
    candidate_rows: Vec<u32>,
    /// Where each batch state's candidates start in `inputs`; one extra entry at the end.
    offsets: Vec<usize>,
    /// a*, `[batch, act_dim]`.
    a_star: Vec<f32>,
    /// min over critics of Q(s, a*), `[batch]`.
    q_star: Vec<f32>,
    /// The dataset (or online) row whose action is a*, `[batch]`.
    a_star_rows: Vec<u32>,
    /// Whether a* came from a peer state rather than s itself, `[batch]`.
    from_peer: Vec<bool>,
    /// The share of each state's candidates that are peer states' actions, `[batch]`: what
    /// `from_peer` would average to if a* were drawn at random from A'.
    peer_candidate_share: Vec<f32>,
}

impl PicWorkspace {
    /// a* of the last [`best_candidates`] call, `[batch, act_dim]`.
    pub fn a_star(&self) -> &[f32] {
        &self.a_star
    }

    /// min over critics of Q(s, a*) of the last call, `[batch]`.
    pub fn q_star(&self) -> &[f32] {
        &self.q_star
    }

    /// The row whose action is a* for each state of the last call, `[batch]`: which candidate
    /// won, for following a* across selections.
    pub fn a_star_rows(&self) -> &[u32] {
        &self.a_star_rows
    }

    /// Share of the batch whose a* is an action of a peer state, not of s itself.
    pub fn peer_action_share(&self) -> f32 {
        if self.from_peer.is_empty() {
            return 0.0;
        }
        self.from_peer.iter().filter(|&&p| p).count() as f32 / self.from_peer.len() as f32
    }

    /// The peer action share a* chosen at random from each A' would have: its chance level,
    /// K/(K + 1) when every state has one action of its own and K peers.
    pub fn peer_action_chance(&self) -> f32 {
        if self.peer_candidate_share.is_empty() {
            return 0.0;
        }
        self.peer_candidate_share.iter().sum::<f32>() / self.peer_candidate_share.len() as f32
    }

    /// What the last selection says about PIC, for the run's logs: `peer_action_share` beside
    /// its chance level `peer_action_chance`, and `q_a_star`, the batch mean of min_i Q(s, a*).
    pub fn push_metrics(&self, metrics: &mut super::Metrics) {
        metrics.push("peer_action_share", f64::from(self.peer_action_share()));
        metrics.push("peer_action_chance", f64::from(self.peer_action_chance()));
        let q_star_sum: f64 = self.q_star.iter().map(|&q| f64::from(q)).sum();
        metrics.push("q_a_star", q_star_sum / self.q_star.len().max(1) as f64);
    }
}

/// Selects a* = argmax over A'(s) of min over critics Q(s, a) for every state of a batch
/// (Eq. 6 / Eq. 11), without gradient.
///
/// `states` are the batch states as the critics see them (`[batch, obs_dim]`, normalised if the
/// critics were trained on normalised states); `rows[b]` is the dataset row of state `b`, whose
/// candidate set comes from `candidates`. `min_q(inputs, n, out)` must write min_i Q_θi of the
/// `n` rows `inputs` (`[n, obs_dim + act_dim]`) into `out[..n]`. The result is in
/// [`PicWorkspace::a_star`].
pub fn best_candidates(
    states: &[f32],
    obs_dim: usize,
    rows: &[usize],
    candidates: &CandidateActions,
    min_q: &mut MinQ,
    ws: &mut PicWorkspace,
) {
    let batch = rows.len();
    let act_dim = candidates.act_dim;
    let width = obs_dim + act_dim;
    debug_assert_eq!(states.len(), batch * obs_dim);

    let online = candidates.online.read().unwrap_or_else(|p| p.into_inner());
    let dataset_rows = candidates.index.len();
    // Rows past the dataset's are online rows (see `CandidateActions`).
    let action_of = |row: usize| match row.checked_sub(dataset_rows) {
        None => candidates.action(row),
        Some(i) => &online.actions[i * act_dim..(i + 1) * act_dim],
    };
    ws.inputs.clear();
    ws.candidate_rows.clear();
    ws.offsets.clear();
    for (b, &row) in rows.iter().enumerate() {
        ws.offsets.push(ws.candidate_rows.len());
        let state = &states[b * obs_dim..(b + 1) * obs_dim];
        let dataset_row = match row.checked_sub(dataset_rows) {
            None => row,
            Some(i) => {
                ws.inputs.extend_from_slice(state);
                ws.inputs.extend_from_slice(action_of(row));
                ws.candidate_rows.push(row as u32);
                online.anchors[i] as usize
            }
        };
        for &candidate in candidates.index.candidates(dataset_row) {
            ws.inputs.extend_from_slice(state);
            ws.inputs.extend_from_slice(action_of(candidate as usize));
            ws.candidate_rows.push(candidate);
        }
    }
    ws.offsets.push(ws.candidate_rows.len());
    let total = ws.candidate_rows.len();
    debug_assert_eq!(ws.inputs.len(), total * width);

    ws.q_min.resize(total, 0.0);
    min_q(&ws.inputs, total, &mut ws.q_min);

    ws.a_star.resize(batch * act_dim, 0.0);
    ws.q_star.resize(batch, 0.0);
    ws.a_star_rows.resize(batch, 0);
    ws.from_peer.resize(batch, false);
    ws.peer_candidate_share.resize(batch, 0.0);
    for (b, &row) in rows.iter().enumerate() {
        let (start, end) = (ws.offsets[b], ws.offsets[b + 1]);
        let from_peer = |candidate_row: usize| {
            if row >= dataset_rows || candidate_row >= dataset_rows {
                candidate_row != row
            } else {
                candidates.index.group_of(candidate_row) != candidates.index.group_of(row)
            }
        };
        let peers = (start..end)
            .filter(|&c| from_peer(ws.candidate_rows[c] as usize))
            .count();
        ws.peer_candidate_share[b] = peers as f32 / (end - start) as f32;
        let mut best = start;
        for c in start + 1..end {
            if ws.q_min[c] > ws.q_min[best] {
                best = c;
            }
        }
        let best_row = ws.candidate_rows[best] as usize;
        ws.a_star[b * act_dim..(b + 1) * act_dim].copy_from_slice(action_of(best_row));
        ws.q_star[b] = ws.q_min[best];
        ws.a_star_rows[b] = best_row as u32;
        ws.from_peer[b] = from_peer(best_row);
    }
}

/// The PIC term δ · mean_b d(π(s_b), a*_b) and its gradient with respect to the policy actions.
///
/// `policy_actions` and `a_star` are `[batch, act_dim]`; the gradient is written into
/// `d_policy_actions` (same shape, overwritten). Where π(s) = a* exactly the L2 norm has no
/// gradient and the subgradient 0 is used.
pub fn pic_term(
    policy_actions: &[f32],
    a_star: &[f32],
    act_dim: usize,
    config: &PicConfig,
    d_policy_actions: &mut [f32],
) -> f32 {
    let batch = policy_actions.len() / act_dim;
    let scale = config.delta / batch as f32;
    let mut total = 0.0f64;
    for b in 0..batch {
        let range = b * act_dim..(b + 1) * act_dim;
        let pi = &policy_actions[range.clone()];
        let target = &a_star[range.clone()];
        let grad = &mut d_policy_actions[range];
        let squared: f32 = pi.iter().zip(target).map(|(p, t)| (p - t) * (p - t)).sum();
        match config.distance {
            PicDistance::L2 => {
                let norm = squared.sqrt();
                total += f64::from(norm);
                let factor = if norm > 0.0 { scale / norm } else { 0.0 };
                for ((g, p), t) in grad.iter_mut().zip(pi).zip(target) {
                    *g = factor * (p - t);
                }
            }
            PicDistance::Squared => {
                total += f64::from(squared);
                for ((g, p), t) in grad.iter_mut().zip(pi).zip(target) {
                    *g = 2.0 * scale * (p - t);
                }
            }
        }
    }
    config.delta * (total / batch as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peers::PeerConfig;

    /// Four states on a line, each with its own action; K = 1.
    fn line_candidates() -> CandidateActions {
        let observations = vec![0.0, 1.0, 2.0, 3.0];
        let actions = vec![-1.0, -0.5, 0.5, 1.0];
        let config = PeerConfig {
            k: 1,
            ..PeerConfig::default()
        };
        let index = PeerIndex::build(&observations, 1, &actions, 1, &config, &|_| {})
            .expect("peer index builds");
        CandidateActions::new(index, actions, 1)
    }

    /// A hand-made pair of critics: Q1 = −(a − 0.4)², Q2 = −(a − 0.6)²; their minimum peaks at 0.5.
    fn hand_made_min_q(inputs: &[f32], n: usize, out: &mut [f32]) {
        for i in 0..n {
            let a = inputs[2 * i + 1];
            let q1 = -(a - 0.4) * (a - 0.4);
            let q2 = -(a - 0.6) * (a - 0.6);
            out[i] = q1.min(q2);
        }
    }

    #[test]
    fn a_star_is_argmax_of_min_over_critics() {
        let candidates = line_candidates();
        let mut ws = PicWorkspace::default();
        // State 2 (own action 0.5) is itself best.
        let states = [1.0, 2.0, 3.0];
        let rows = [1, 2, 3];
        best_candidates(
            &states,
            1,
            &rows,
            &candidates,
            &mut hand_made_min_q,
            &mut ws,
        );
        // State 1's two peers tie at distance 1; the smaller group wins, so its peer is state 0
        // (action −1), and its own −0.5 stays the better of the two.
        assert_eq!(ws.a_star()[0], -0.5);
        assert_eq!(ws.a_star()[1], 0.5);
        // State 3 (own 1.0) has peer 2 (0.5), which the min of the critics prefers.
        assert_eq!(ws.a_star()[2], 0.5);
        assert!(ws.peer_action_share() > 0.0);
    }

    #[test]
    fn pic_metrics_put_the_peer_share_beside_its_chance_level() {
        let candidates = line_candidates();
        let mut ws = PicWorkspace::default();
        // K = 1 and one action per state: half of every A' is a peer's, whatever a* is.
        best_candidates(
            &[1.0, 2.0, 3.0],
            1,
            &[1, 2, 3],
            &candidates,
            &mut hand_made_min_q,
            &mut ws,
        );
        assert_eq!(ws.peer_action_chance(), 0.5);
        let mut metrics = crate::algos::Metrics::default();
        ws.push_metrics(&mut metrics);
        // a* of states 1, 2, 3 is −0.5 (own), 0.5 (own), 0.5 (state 2's): one of three.
        assert_eq!(
            metrics.get("peer_action_share"),
            Some(f64::from(1.0f32 / 3.0))
        );
        assert_eq!(metrics.get("peer_action_chance"), Some(0.5));
        let q_star: f64 = ws.q_star().iter().map(|&q| f64::from(q)).sum::<f64>() / 3.0;
        assert_eq!(metrics.get("q_a_star"), Some(q_star));
    }

    #[test]
    fn a_star_uses_min_not_max_of_critics() {
        let candidates = line_candidates();
        let mut ws = PicWorkspace::default();
        // Critic 1 loves a = −1, critic 2 hates it: the minimum must reject −1.
        let mut min_q = |inputs: &[f32], n: usize, out: &mut [f32]| {
            for i in 0..n {
                let a = inputs[2 * i + 1];
                let q1: f32 = if a == -1.0 { 10.0 } else { 0.0 };
                let q2 = if a == -1.0 { -10.0 } else { a };
                out[i] = q1.min(q2);
            }
        };
        best_candidates(&[0.0], 1, &[0], &candidates, &mut min_q, &mut ws);
        assert_eq!(ws.a_star()[0], -0.5);
        assert_eq!(ws.q_star()[0], -0.5);
    }

    #[test]
    fn pic_term_is_zero_when_policy_hits_a_star() {
        let a_star = [0.3, -0.2, 0.9, 0.1];
        let mut grad = [1.0; 4];
        let loss = pic_term(&a_star, &a_star, 2, &PicConfig::default(), &mut grad);
        assert_eq!(loss, 0.0);
        assert_eq!(grad, [0.0; 4]);
    }

    #[test]
    fn pic_term_is_delta_times_mean_euclidean_distance() {
        let config = PicConfig {
            delta: 2.0,
            ..PicConfig::default()
        };
        let policy = [3.0, 4.0, 0.0, 0.0];
        let a_star = [0.0, 0.0, 0.0, 1.0];
        let mut grad = [0.0; 4];
        let loss = pic_term(&policy, &a_star, 2, &config, &mut grad);
        // Distances 5 and 1: δ · mean = 2 · 3.
        assert!((loss - 6.0).abs() < 1e-6);
        // d/dπ of δ/B · ‖π − a*‖ = δ/B · (π − a*)/‖π − a*‖.
        let expected = [0.6, 0.8, 0.0, -1.0];
        for (g, e) in grad.iter().zip(expected) {
            assert!((g - e).abs() < 1e-6, "{grad:?}");
        }
    }

    #[test]
    fn pic_term_gradient_matches_finite_difference() {
        for distance in [PicDistance::L2, PicDistance::Squared] {
            let config = PicConfig {
                delta: 1.5,
                distance,
                ..PicConfig::default()
            };
            let policy = [0.3f32, -0.7, 0.2, 0.5, -0.1, 0.9];
            let a_star = [-0.4f32, 0.1, 0.6, 0.5, 0.4, -0.2];
            let mut grad = [0.0; 6];
            pic_term(&policy, &a_star, 3, &config, &mut grad);
            let eps = 1e-3;
            for i in 0..policy.len() {
                let mut plus = policy;
                let mut minus = policy;
                plus[i] += eps;
                minus[i] -= eps;
                let mut scratch = [0.0; 6];
                let numeric = (pic_term(&plus, &a_star, 3, &config, &mut scratch)
                    - pic_term(&minus, &a_star, 3, &config, &mut scratch))
                    / (2.0 * eps);
                assert!(
                    (numeric - grad[i]).abs() < 2e-3,
                    "{distance:?} component {i}: numeric {numeric}, analytic {}",
                    grad[i]
                );
            }
        }
    }

    #[test]
    fn critic_aggregations_score_as_named_and_only_random_double_q_draws() {
        let critics = [vec![1.0f32, 5.0], vec![3.0, -2.0], vec![2.0, f32::NAN]];
        let critic = |i: usize| critics[i].as_slice();
        let mut out = [0.0f32; 2];
        CriticAggregation::Min.aggregate(&[0, 1], critic, &mut out);
        assert_eq!(out, [1.0, -2.0]);
        CriticAggregation::Mean.aggregate(&[0, 1], critic, &mut out);
        assert_eq!(out, [2.0, 1.5]);
        CriticAggregation::Min.aggregate(&[0, 1, 2], critic, &mut out);
        assert!(
            out[0] == 1.0 && out[1].is_nan(),
            "a NaN critic shows: {out:?}"
        );

        let mut rng = crate::rng::seeded(4);
        let untouched = rng.clone();
        let mut chosen = Vec::new();
        for aggregation in [CriticAggregation::Min, CriticAggregation::Mean] {
            aggregation.scoring_critics(10, &mut rng, &mut chosen);
            assert_eq!(chosen, (0..10).collect::<Vec<_>>());
        }
        CriticAggregation::RandomDoubleQ.scoring_critics(2, &mut rng, &mut chosen);
        assert_eq!((chosen.as_slice(), &rng), (&[0, 1][..], &untouched));
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..400 {
            CriticAggregation::RandomDoubleQ.scoring_critics(5, &mut rng, &mut chosen);
            assert_eq!(chosen.len(), 2);
            assert_ne!(chosen[0], chosen[1]);
            seen.insert((chosen[0].min(chosen[1]), chosen[0].max(chosen[1])));
        }
        assert_eq!(seen.len(), 10, "every pair of 5 critics is drawn");
    }

    #[test]
    fn an_online_row_scores_its_own_action_and_its_anchors_candidates() {
        let candidates = line_candidates();
        // Online row 4 holds action 0.55 and is anchored to state 3 (own 1.0, peer 0.5).
        candidates.push_online(&[0.55], 3);
        candidates.push_online(&[-0.9], 0);
        assert_eq!(candidates.online_rows(), 2);
        let mut ws = PicWorkspace::default();
        let mut seen = Vec::new();
        let mut recording = |inputs: &[f32], n: usize, out: &mut [f32]| {
            seen = (0..n).map(|i| inputs[2 * i + 1]).collect();
            hand_made_min_q(inputs, n, out);
        };
        best_candidates(
            &[3.1, 0.2],
            1,
            &[4, 5],
            &candidates,
            &mut recording,
            &mut ws,
        );
        // Row 4: 0.55, then state 3's 1.0 and 0.5; row 5: −0.9, then state 0's −1 and −0.5.
        assert_eq!(seen, [0.55, 1.0, 0.5, -0.9, -1.0, -0.5]);
        // min(Q1, Q2) is −0.0225 at 0.55 and −0.01 at 0.5, so row 4 takes its anchor's peer
        // action; row 5 takes −0.5 (−0.81) over its own −0.9 (−1.69).
        assert_eq!(ws.a_star(), &[0.5, -0.5]);
        assert_eq!(ws.peer_action_share(), 1.0);
    }
}
