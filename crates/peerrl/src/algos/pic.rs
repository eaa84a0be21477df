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
//! passes a closure that evaluates chosen critics on a block of `[s, a]` rows, so TD3's two
//! critics, an N-member ensemble and IQL's twin Q all use the same code. Under the minimum the
//! selection is lazy but exact: one critic scores every candidate, which bounds each candidate's
//! minimum from above, and the other critics score only the candidates whose bound can still
//! beat the best minimum found, in order of their bound, and the last of those one critic at a
//! time until their minimum so far falls below the best. a* is the one the full evaluation
//! would pick, with the same score to the bit.
//! Differences from the paper: ties in the argmax go to the earliest candidate, and the
//! candidate lists put the state's own actions first, so a tie prefers the state's own
//! behaviour action; the `squared` distance is an ablation the paper does not run.

use std::sync::RwLock;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::peers::{MetricConfig, PeerIndex, PeerMetric};
use crate::rng::Rng;

/// Writes the values of the critics numbered in `critics` on `n` rows `[s, a]` (`inputs`) into
/// `out`, critic `critics[j]`'s at `out[j * n..(j + 1) * n]`. A row's value must not depend on
/// the other rows of the call (every `nn` network guarantees it), which is what lets
/// [`best_candidates`] score only the candidates that can still win.
pub type CriticScores<'a> = dyn FnMut(&[usize], &[f32], usize, &mut [f32]) + 'a;

/// The critics a* is chosen with: the rule, the critics it takes this time (from
/// [`CriticAggregation::scoring_critics`]) and a way to evaluate them.
pub struct CandidateScoring<'s, 'f> {
    /// How the critics' values of a candidate become its score.
    pub aggregation: CriticAggregation,
    /// The critics that score, by number.
    pub critics: &'s [usize],
    /// Evaluates critics on candidate rows.
    pub score: &'s mut CriticScores<'f>,
}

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
    /// The aggregated score of every candidate row (evaluating every critic on every row).
    q_min: Vec<f32>,
    /// Every scoring critic's value of every candidate row, `[critics, total]`.
    scores: Vec<f32>,
    /// The first scoring critic's value of every candidate row: each row's upper bound on its
    /// minimum over the critics.
    bounds: Vec<f32>,
    /// Each state's candidates (positions in `inputs`) by falling bound, ties by position.
    order: Vec<u32>,
    /// Per state: how far down `order` the lazy selection has gone.
    next: Vec<usize>,
    /// Per state: the position of the best candidate scored so far and its minimum.
    best: Vec<Option<(usize, f32)>>,
    /// States whose a* is not settled yet.
    pending: Vec<usize>,
    /// The candidates of one lazy round: positions, their states, their rows `[s, a]`, the
    /// values of the critics scoring them, `[critics, round]`, and their minimum so far.
    round: Vec<usize>,
    round_states: Vec<usize>,
    round_inputs: Vec<f32>,
    round_scores: Vec<f32>,
    round_q: Vec<f32>,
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
/// candidate set comes from `candidates`. `scoring` names the critics and evaluates them. The
/// result is in [`PicWorkspace::a_star`].
pub fn best_candidates(
    states: &[f32],
    obs_dim: usize,
    rows: &[usize],
    candidates: &CandidateActions,
    scoring: CandidateScoring<'_, '_>,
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

    let lazy = scoring.aggregation != CriticAggregation::Mean && scoring.critics.len() >= 2;
    if !(lazy && select_lazily(scoring.critics, scoring.score, width, ws)) {
        score_every_candidate(scoring, total, ws);
    }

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
        let (position, q) = ws.best[b].expect("every state has a scored candidate");
        let best_row = ws.candidate_rows[position] as usize;
        ws.a_star[b * act_dim..(b + 1) * act_dim].copy_from_slice(action_of(best_row));
        ws.q_star[b] = q;
        ws.a_star_rows[b] = best_row as u32;
        ws.from_peer[b] = from_peer(best_row);
    }
}

/// Scores every candidate with every scoring critic and keeps, per state, the earliest candidate
/// of the highest score (`>` decides, so a NaN first candidate stays and a later NaN never wins).
fn score_every_candidate(scoring: CandidateScoring<'_, '_>, total: usize, ws: &mut PicWorkspace) {
    let critics = scoring.critics;
    ws.scores.resize(critics.len() * total, 0.0);
    (scoring.score)(critics, &ws.inputs, total, &mut ws.scores);
    ws.q_min.resize(total, 0.0);
    let scores = &ws.scores;
    let of_critic = |i: usize| {
        let j = critics
            .iter()
            .position(|&c| c == i)
            .expect("a scoring critic");
        &scores[j * total..(j + 1) * total]
    };
    scoring
        .aggregation
        .aggregate(critics, of_critic, &mut ws.q_min[..total]);
    ws.best.clear();
    for window in ws.offsets.windows(2) {
        let mut best = window[0];
        for c in window[0] + 1..window[1] {
            if ws.q_min[c] > ws.q_min[best] {
                best = c;
            }
        }
        ws.best.push(Some((best, ws.q_min[best])));
    }
}

/// The same choice as [`score_every_candidate`] under the minimum, found by scoring with the
/// other critics only the candidates whose first-critic value (an upper bound on their minimum)
/// can still beat, or tie from an earlier position, the best minimum found so far, taking each
/// state's candidates by falling bound; the last of them one critic at a time, each dropped
/// once its minimum so far can no longer win. Returns false, having chosen nothing, when a
/// critic gives a NaN on a candidate it scores, whose handling the full evaluation defines.
fn select_lazily(
    critics: &[usize],
    score: &mut CriticScores,
    width: usize,
    ws: &mut PicWorkspace,
) -> bool {
    let (first, others) = critics.split_first().expect("at least one critic scores");
    let total = ws.candidate_rows.len();
    let batch = ws.offsets.len() - 1;
    ws.bounds.resize(total, 0.0);
    score(
        std::slice::from_ref(first),
        &ws.inputs,
        total,
        &mut ws.bounds,
    );
    if ws.bounds.iter().any(|q| q.is_nan()) {
        return false;
    }
    let bounds = &ws.bounds;
    ws.order.clear();
    ws.order.extend(0..total as u32);
    for window in ws.offsets.windows(2) {
        // No NaN is left, so `partial_cmp` orders totally, and treats −0 and +0 as ties the way
        // the full evaluation's `>` does.
        ws.order[window[0]..window[1]].sort_unstable_by(|&x, &y| {
            let by_bound = bounds[y as usize].partial_cmp(&bounds[x as usize]);
            by_bound.expect("no NaN bound").then(x.cmp(&y))
        });
    }
    ws.next.clear();
    ws.next.extend_from_slice(&ws.offsets[..batch]);
    ws.best.clear();
    ws.best.resize(batch, None);
    ws.pending.clear();
    ws.pending.extend(0..batch);
    // One candidate a state first, then two, each round one batched pass of the other critics;
    // then all that can still win, critic by critic.
    for take in [1, 2, usize::MAX] {
        ws.round.clear();
        ws.round_states.clear();
        ws.round_inputs.clear();
        ws.pending.retain(|&b| ws.next[b] < ws.offsets[b + 1]);
        for &b in &ws.pending {
            let end = ws.offsets[b + 1];
            let mut taken = 0;
            while taken < take && ws.next[b] < end {
                let c = ws.order[ws.next[b]] as usize;
                if let Some((best, q)) = ws.best[b] {
                    let bound = ws.bounds[c];
                    if bound < q || (bound == q && c > best) {
                        // Every later candidate's bound is lower still, or equal from later on.
                        ws.next[b] = end;
                        break;
                    }
                }
                ws.next[b] += 1;
                taken += 1;
                ws.round.push(c);
                ws.round_states.push(b);
                ws.round_inputs
                    .extend_from_slice(&ws.inputs[c * width..(c + 1) * width]);
            }
        }
        if ws.round.is_empty() {
            break;
        }
        // The round's minima so far: each candidate's bound.
        ws.round_q.clear();
        ws.round_q.extend(ws.round.iter().map(|&c| ws.bounds[c]));
        if take == usize::MAX {
            // Every candidate left can still win on its bound. One critic at a time, each
            // keeps the ones whose minimum so far can still beat their state's best: a minimum
            // only falls, so one critic's low value settles what the rest would confirm.
            for critic in others {
                if !score_round(std::slice::from_ref(critic), score, width, ws) {
                    return false;
                }
                keep_round_candidates_that_can_win(width, ws);
            }
        } else if !score_round(others, score, width, ws) {
            return false;
        }
        for (j, (&c, &b)) in ws.round.iter().zip(&ws.round_states).enumerate() {
            let q = ws.round_q[j];
            let better = match ws.best[b] {
                None => true,
                Some((best, best_q)) => q > best_q || (q == best_q && c < best),
            };
            if better {
                ws.best[b] = Some((c, q));
            }
        }
    }
    true
}

/// Scores the round's candidates with `critics` and lowers each one's minimum so far by their
/// values, in their order: the minimum as `CriticAggregation::aggregate` takes it, down to the
/// sign of a zero. False, with nothing lowered, when a critic gives a NaN.
fn score_round(
    critics: &[usize],
    score: &mut CriticScores,
    width: usize,
    ws: &mut PicWorkspace,
) -> bool {
    let n = ws.round.len();
    if n == 0 {
        return true;
    }
    ws.round_scores.resize(critics.len() * n, 0.0);
    score(
        critics,
        &ws.round_inputs[..n * width],
        n,
        &mut ws.round_scores,
    );
    if ws.round_scores.iter().any(|q| q.is_nan()) {
        return false;
    }
    for (j, q) in ws.round_q.iter_mut().enumerate() {
        for k in 0..critics.len() {
            let v = ws.round_scores[k * n + j];
            if v < *q {
                *q = v;
            }
        }
    }
    true
}

/// Drops from the round the candidates whose minimum so far is below their state's best (or
/// equal to it from a later position): their full minimum can only be lower.
fn keep_round_candidates_that_can_win(width: usize, ws: &mut PicWorkspace) {
    let mut kept = 0;
    for j in 0..ws.round.len() {
        let (c, b, q) = (ws.round[j], ws.round_states[j], ws.round_q[j]);
        let can_win = match ws.best[b] {
            None => true,
            Some((best, best_q)) => q > best_q || (q == best_q && c < best),
        };
        if can_win {
            ws.round[kept] = c;
            ws.round_states[kept] = b;
            ws.round_q[kept] = q;
            ws.round_inputs
                .copy_within(j * width..(j + 1) * width, kept * width);
            kept += 1;
        }
    }
    ws.round.truncate(kept);
    ws.round_states.truncate(kept);
    ws.round_q.truncate(kept);
    ws.round_inputs.truncate(kept * width);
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
    fn hand_made_critics(named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]) {
        for (j, &i) in named.iter().enumerate() {
            let peak = [0.4, 0.6][i];
            for r in 0..n {
                let a = inputs[2 * r + 1];
                out[j * n + r] = -(a - peak) * (a - peak);
            }
        }
    }

    /// The minimum over critics 0 and 1 of `score`.
    fn min_of_two<'s, 'f>(score: &'s mut CriticScores<'f>) -> CandidateScoring<'s, 'f> {
        CandidateScoring {
            aggregation: CriticAggregation::Min,
            critics: &[0, 1],
            score,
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
            min_of_two(&mut hand_made_critics),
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
            min_of_two(&mut hand_made_critics),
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
        let mut score = |named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]| {
            for (j, &i) in named.iter().enumerate() {
                for r in 0..n {
                    let a = inputs[2 * r + 1];
                    out[j * n + r] = match (i, a == -1.0) {
                        (0, true) => 10.0,
                        (0, false) => 0.0,
                        (_, true) => -10.0,
                        (_, false) => a,
                    };
                }
            }
        };
        best_candidates(
            &[0.0],
            1,
            &[0],
            &candidates,
            min_of_two(&mut score),
            &mut ws,
        );
        assert_eq!(ws.a_star()[0], -0.5);
        assert_eq!(ws.q_star()[0], -0.5);
    }

    /// 300 states on a line with actions on a coarse grid (so candidate rows repeat) and K = 10.
    fn grid_candidates() -> (Vec<f32>, CandidateActions) {
        let observations: Vec<f32> = (0..300).map(|i| (i as f32 * 0.61).sin() * 3.0).collect();
        let actions: Vec<f32> = (0..300)
            .map(|i| ((i * 7 % 11) as f32 - 5.0) / 5.0)
            .collect();
        let config = PeerConfig {
            k: 10,
            ..PeerConfig::default()
        };
        let index = PeerIndex::build(&observations, 1, &actions, 1, &config, &|_| {})
            .expect("peer index builds");
        (
            observations.clone(),
            CandidateActions::new(index, actions, 1),
        )
    }

    /// Critics whose values sit on a grid of quarters, so candidates tie often, −0 and +0
    /// among them; `nan_at` puts a NaN into critic 1's value of rows whose action is that value.
    fn tied_critics(nan_at: Option<f32>) -> impl FnMut(&[usize], &[f32], usize, &mut [f32]) {
        move |named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]| {
            for (j, &i) in named.iter().enumerate() {
                for r in 0..n {
                    let (state, action) = (inputs[2 * r], inputs[2 * r + 1]);
                    let raw = (action * 3.0 + i as f32 * 0.37 * state).sin() * 0.6;
                    out[j * n + r] = match nan_at {
                        Some(a) if i == 1 && action == a => f32::NAN,
                        _ => (raw * 4.0).round() / 4.0,
                    };
                }
            }
        }
    }

    /// How many candidate rows the states of `rows` have in all.
    fn candidate_count(rows: &[usize], candidates: &CandidateActions) -> usize {
        rows.iter()
            .map(|&r| candidates.index().candidates(r).len())
            .sum()
    }

    /// Runs the selection, then the full evaluation on the same candidates, and requires the
    /// same winner and the same score bits for every state.
    fn assert_lazy_choice_is_the_full_one(
        scoring: CandidateScoring<'_, '_>,
        states: &[f32],
        rows: &[usize],
        candidates: &CandidateActions,
    ) {
        let (aggregation, critics) = (scoring.aggregation, scoring.critics.to_vec());
        let score = scoring.score;
        let mut ws = PicWorkspace::default();
        best_candidates(
            states,
            1,
            rows,
            candidates,
            CandidateScoring {
                aggregation,
                critics: &critics,
                score: &mut *score,
            },
            &mut ws,
        );
        let chosen = ws.best.clone();
        let full = CandidateScoring {
            aggregation,
            critics: &critics,
            score,
        };
        score_every_candidate(full, ws.candidate_rows.len(), &mut ws);
        for (b, (lazy, full)) in chosen.iter().zip(&ws.best).enumerate() {
            let (lazy, full) = (lazy.unwrap(), full.unwrap());
            assert_eq!(
                (lazy.0, lazy.1.to_bits()),
                (full.0, full.1.to_bits()),
                "state {b}, critics {critics:?}: lazy {lazy:?}, full {full:?}"
            );
        }
    }

    #[test]
    fn the_lazy_selection_picks_what_scoring_every_candidate_picks_ties_included() {
        let (observations, candidates) = grid_candidates();
        let rows: Vec<usize> = (0..300).step_by(3).collect();
        let states: Vec<f32> = rows.iter().map(|&r| observations[r]).collect();
        for critics in [&[0, 1][..], &[0, 1, 2], &[4, 1, 3, 0, 2], &[3, 1]] {
            for aggregation in [CriticAggregation::Min, CriticAggregation::RandomDoubleQ] {
                for nan_at in [None, Some(0.2)] {
                    let mut score = tied_critics(nan_at);
                    let scoring = CandidateScoring {
                        aggregation,
                        critics,
                        score: &mut score,
                    };
                    assert_lazy_choice_is_the_full_one(scoring, &states, &rows, &candidates);
                }
            }
        }
    }

    #[test]
    fn the_lazy_selection_scores_few_candidates_with_real_critics_and_picks_the_same() {
        let (observations, candidates) = grid_candidates();
        let rows: Vec<usize> = (0..300).collect();
        let mut rng = crate::rng::seeded(9);
        // Trained critics agree closely; these are one network and four slight variations of it.
        let mut critics = crate::nn::EnsembleMlp::new(5, &[2, 32, 32, 1], &mut rng).unwrap();
        let shared = critics.member_params(0).to_vec();
        for member in 1..5 {
            for (p, &q) in critics.member_params_mut(member).iter_mut().zip(&shared) {
                *p = q * (1.0 + 0.05 * rng.random_range(-1.0f32..1.0));
            }
        }
        let mut ensemble_ws = critics.workspace(1);
        let mut rows_seen_by_others = 0;
        let mut score = |named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]| {
            if named.len() < critics.num_members() {
                rows_seen_by_others += n;
            }
            let q = critics.forward_members(named, inputs, n, &mut ensemble_ws);
            for (j, &i) in named.iter().enumerate() {
                out[j * n..(j + 1) * n].copy_from_slice(&q[i * n..(i + 1) * n]);
            }
        };
        let scoring = CandidateScoring {
            aggregation: CriticAggregation::Min,
            critics: &[0, 1, 2, 3, 4],
            score: &mut score,
        };
        assert_lazy_choice_is_the_full_one(scoring, &observations, &rows, &candidates);
        let total = candidate_count(&rows, &candidates);
        // The lazy pass scored the rest on fewer rows than all; the full pass then scored all.
        assert!(
            rows_seen_by_others - total < total / 4,
            "the other critics scored {} of {total} candidates",
            rows_seen_by_others - total
        );
    }

    #[test]
    fn the_last_round_drops_a_candidate_at_the_first_critic_that_rules_it_out() {
        let (observations, candidates) = grid_candidates();
        let rows: Vec<usize> = (0..300).collect();
        // Critic 0 bounds nothing (the same value everywhere); critic 1 is the minimum, the
        // action itself; critics 2 and 3 agree with critic 0. Past the first rounds, critic 1
        // alone rules out every candidate below its state's best.
        let mut rows_scored = [0usize; 4];
        let mut score = |named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]| {
            for (j, &i) in named.iter().enumerate() {
                rows_scored[i] += n;
                for r in 0..n {
                    out[j * n + r] = if i == 1 { inputs[2 * r + 1] } else { 10.0 };
                }
            }
        };
        let scoring = CandidateScoring {
            aggregation: CriticAggregation::Min,
            critics: &[0, 1, 2, 3],
            score: &mut score,
        };
        assert_lazy_choice_is_the_full_one(scoring, &observations, &rows, &candidates);
        let total = candidate_count(&rows, &candidates);
        // The full pass at the end scored every row once with every critic.
        let lazy = rows_scored.map(|n| n - total);
        assert_eq!(lazy[0], total, "the first critic bounds every candidate");
        assert!(
            lazy[2] < lazy[1] * 3 / 5 && lazy[3] == lazy[2],
            "critics 2 and 3 score only what critic 1 left: {lazy:?}"
        );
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
        let mut recording = |named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]| {
            // The first critic scores every candidate; the others only those still in the race.
            if named[0] == 0 {
                seen = (0..n).map(|i| inputs[2 * i + 1]).collect();
            }
            hand_made_critics(named, inputs, n, out);
        };
        best_candidates(
            &[3.1, 0.2],
            1,
            &[4, 5],
            &candidates,
            min_of_two(&mut recording),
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
