//! The replay buffer of online training: transitions appended as they happen, the oldest
//! overwritten once the buffer is full, sampled into a [`Batch`] by the same code as a
//! [`Dataset`](super::Dataset).
//!
//! Storage grows with the data up to the capacity (a 1M-transition buffer of a short run
//! allocates only what it holds) and is then reused as a ring. Rows are kept in slot order;
//! [`ReplayBuffer::to_parts`] gives them oldest first, the order a D4RL replay file lists them.

use super::DataError;
use super::d4rl::{SimulatorStates, StateColumn};
use super::dataset::DatasetParts;
use super::sampler::{Batch, TransitionRows, sample_rows_into};
use crate::rng::Rng;

/// One transition as it is stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// s, `[obs_dim]`.
    pub observation: &'a [f32],
    /// a, `[act_dim]`.
    pub action: &'a [f32],
    /// r.
    pub reward: f32,
    /// s′, `[obs_dim]`.
    pub next_observation: &'a [f32],
    /// The episode terminated after this step (no bootstrapping past it).
    pub terminal: bool,
    /// The episode was truncated by its time limit after this step (bootstrapping continues).
    pub timeout: bool,
    /// The simulator state behind `observation`, for buffers that keep it.
    pub physics: Option<StateRow<'a>>,
}

/// One simulator state as a transition carries it: `qpos`, `qvel` and the further named
/// values (see [`SimulatorStates`]), in the buffer's column order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateRow<'a> {
    /// Generalised positions.
    pub qpos: &'a [f64],
    /// Generalised velocities.
    pub qvel: &'a [f64],
    /// The further values, by name.
    pub extras: &'a [(&'static str, Vec<f64>)],
}

/// A bounded store of transitions (see the module documentation).
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    capacity: usize,
    /// The slot the next transition goes to once the buffer is full.
    next: usize,
    pushed: u64,
    rows: DatasetParts,
    physics: Option<SimulatorStates>,
}

impl ReplayBuffer {
    /// An empty buffer holding at most `capacity` transitions of the given dimensions.
    ///
    /// # Errors
    /// [`DataError::ZeroDimension`] for a zero `obs_dim` or `act_dim`,
    /// [`DataError::ZeroCapacity`] for a zero `capacity`.
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Result<Self, DataError> {
        if obs_dim == 0 {
            return Err(DataError::ZeroDimension { field: "obs_dim" });
        }
        if act_dim == 0 {
            return Err(DataError::ZeroDimension { field: "act_dim" });
        }
        if capacity == 0 {
            return Err(DataError::ZeroCapacity);
        }
        Ok(Self {
            capacity,
            next: 0,
            pushed: 0,
            rows: DatasetParts::empty(obs_dim, act_dim),
            physics: None,
        })
    }

    /// The same buffer keeping the simulator state of every transition too, in the columns of
    /// `columns` (its rows, if any, are dropped).
    pub fn with_physics(mut self, columns: SimulatorStates) -> Self {
        let mut columns = columns;
        columns.qpos.clear();
        columns.qvel.clear();
        for column in &mut columns.extras {
            column.values.clear();
        }
        self.physics = Some(columns);
        self
    }

    /// The most transitions it holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Whether `other` stores transitions of the same dimensions and the same simulator-state
    /// columns.
    pub fn same_columns(&self, other: &ReplayBuffer) -> bool {
        (self.rows.obs_dim, self.rows.act_dim) == (other.rows.obs_dim, other.rows.act_dim)
            && match (&self.physics, &other.physics) {
                (Some(a), Some(b)) => a.same_columns(b),
                (None, None) => true,
                _ => false,
            }
    }

    /// Transitions held now (at most the capacity).
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether it holds nothing.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Transitions pushed since it was made, overwritten ones included.
    pub fn total_pushed(&self) -> u64 {
        self.pushed
    }

    /// Components per observation.
    pub fn obs_dim(&self) -> usize {
        self.rows.obs_dim
    }

    /// Components per action.
    pub fn act_dim(&self) -> usize {
        self.rows.act_dim
    }

    /// Appends `transition`, overwriting the oldest one when full.
    ///
    /// # Panics
    /// If a slice's length differs from the buffer's dimensions, or the transition carries a
    /// simulator state exactly when the buffer does not (or of other widths): one buffer
    /// serves one environment, so a mismatch is a bug of the caller.
    pub fn push(&mut self, transition: &Transition<'_>) {
        let (obs_dim, act_dim) = (self.rows.obs_dim, self.rows.act_dim);
        assert_eq!(transition.observation.len(), obs_dim, "observation length");
        assert_eq!(transition.action.len(), act_dim, "action length");
        assert_eq!(
            transition.next_observation.len(),
            obs_dim,
            "next observation length"
        );
        match (&self.physics, transition.physics) {
            (Some(columns), Some(state)) => {
                assert_eq!(
                    (state.qpos.len(), state.qvel.len()),
                    (columns.nq, columns.nv),
                    "qpos/qvel"
                );
                assert!(
                    columns.extras.len() == state.extras.len()
                        && columns
                            .extras
                            .iter()
                            .zip(state.extras)
                            .all(|(c, (name, values))| c.name == *name && c.width == values.len()),
                    "the transition's further state values do not match the buffer's columns"
                );
            }
            (None, None) => {}
            _ => panic!("the transition's simulator state does not match the buffer's"),
        }
        self.pushed += 1;
        if self.rows.len() < self.capacity {
            self.rows.push(
                transition.observation,
                transition.action,
                transition.reward,
                transition.next_observation,
                transition.terminal,
                transition.timeout,
            );
            if let (Some(columns), Some(state)) = (&mut self.physics, transition.physics) {
                columns.qpos.extend_from_slice(state.qpos);
                columns.qvel.extend_from_slice(state.qvel);
                for (column, (_, values)) in columns.extras.iter_mut().zip(state.extras) {
                    column.values.extend_from_slice(values);
                }
            }
            return;
        }
        let slot = self.next;
        self.next = (self.next + 1) % self.capacity;
        let rows = &mut self.rows;
        rows.observations[slot * obs_dim..(slot + 1) * obs_dim]
            .copy_from_slice(transition.observation);
        rows.actions[slot * act_dim..(slot + 1) * act_dim].copy_from_slice(transition.action);
        rows.rewards[slot] = transition.reward;
        rows.next_observations[slot * obs_dim..(slot + 1) * obs_dim]
            .copy_from_slice(transition.next_observation);
        rows.terminals[slot] = transition.terminal;
        rows.timeouts[slot] = transition.timeout;
        if let (Some(columns), Some(state)) = (&mut self.physics, transition.physics) {
            let (nq, nv) = (columns.nq, columns.nv);
            columns.qpos[slot * nq..(slot + 1) * nq].copy_from_slice(state.qpos);
            columns.qvel[slot * nv..(slot + 1) * nv].copy_from_slice(state.qvel);
            for (column, (_, values)) in columns.extras.iter_mut().zip(state.extras) {
                let width = column.width;
                column.values[slot * width..(slot + 1) * width].copy_from_slice(values);
            }
        }
    }

    /// Fills `batch` with `batch.size` transitions drawn uniformly with replacement, exactly as
    /// [`Dataset::sample_into`](super::Dataset::sample_into) draws them; `batch.indices` holds
    /// buffer slots. Allocates nothing.
    ///
    /// # Panics
    /// If the buffer is empty, or as [`Dataset::sample_into`](super::Dataset::sample_into).
    pub fn sample_into(&self, rng: &mut Rng, batch: &mut Batch) {
        sample_rows_into(self, rng, batch);
    }

    /// A copy of the held transitions, oldest first, and their simulator states if kept.
    pub fn to_parts(&self) -> (DatasetParts, Option<SimulatorStates>) {
        let all = self.newest(self.rows.len());
        (all.rows, all.physics)
    }
}

impl ReplayBuffer {
    /// The newest `count` transitions (all of them when fewer are held), oldest first, in a
    /// buffer of their own that holds exactly them: what a loop that seeds its buffer with a
    /// dataset needs to keep of it.
    pub fn newest(&self, count: usize) -> ReplayBuffer {
        let held = self.rows.len();
        let kept = count.min(held);
        // Slot of the oldest held row; the newest `kept` rows are the logical rows
        // held - kept..held, at most two runs of slots either side of the ring's seam.
        let oldest = if held < self.capacity { 0 } else { self.next };
        let first = (oldest + held - kept) % held.max(1);
        let runs = if first + kept <= held {
            [first..first + kept, 0..0]
        } else {
            [first..held, 0..first + kept - held]
        };
        let take = |values: &[f32], width: usize| rows_of_runs(values, width, &runs);
        let take_f64 = |values: &[f64], width: usize| rows_of_runs(values, width, &runs);
        let take_bool = |values: &[bool]| rows_of_runs(values, 1, &runs);
        let parts = &self.rows;
        let rows = DatasetParts {
            obs_dim: parts.obs_dim,
            act_dim: parts.act_dim,
            observations: take(&parts.observations, parts.obs_dim),
            actions: take(&parts.actions, parts.act_dim),
            rewards: take(&parts.rewards, 1),
            next_observations: take(&parts.next_observations, parts.obs_dim),
            terminals: take_bool(&parts.terminals),
            timeouts: take_bool(&parts.timeouts),
        };
        let physics = self.physics.as_ref().map(|columns| SimulatorStates {
            nq: columns.nq,
            nv: columns.nv,
            qpos: take_f64(&columns.qpos, columns.nq),
            qvel: take_f64(&columns.qvel, columns.nv),
            extras: columns
                .extras
                .iter()
                .map(|c| StateColumn {
                    name: c.name.clone(),
                    width: c.width,
                    values: take_f64(&c.values, c.width),
                })
                .collect(),
        });
        ReplayBuffer {
            capacity: kept.max(1),
            next: 0,
            pushed: kept as u64,
            rows,
            physics,
        }
    }
}

/// The rows of `values` (`width` values each) in the slot ranges `runs`, one after another.
fn rows_of_runs<T: Copy>(values: &[T], width: usize, runs: &[std::ops::Range<usize>]) -> Vec<T> {
    runs.iter()
        .flat_map(|r| &values[r.start * width..r.end * width])
        .copied()
        .collect()
}

/// A buffer's whole state in its own slot order, to save it and restore it exactly (the same
/// slots, so the same batches are drawn afterwards).
#[derive(Clone, Copy, Debug)]
pub struct ReplayState<'a> {
    /// The most transitions it holds.
    pub capacity: usize,
    /// The slot the next transition goes to once full.
    pub next: usize,
    /// Transitions pushed since it was made.
    pub pushed: u64,
    /// The held transitions, by slot.
    pub rows: &'a DatasetParts,
    /// Their simulator states, if kept.
    pub physics: Option<&'a SimulatorStates>,
}

impl ReplayBuffer {
    /// The buffer's state, borrowed (see [`ReplayState`]).
    pub fn state(&self) -> ReplayState<'_> {
        ReplayState {
            capacity: self.capacity,
            next: self.next,
            pushed: self.pushed,
            rows: &self.rows,
            physics: self.physics.as_ref(),
        }
    }

    /// The buffer [`ReplayBuffer::state`] described.
    ///
    /// # Errors
    /// [`DataError::InvalidReplay`] when the parts do not fit together.
    pub fn from_state(
        capacity: usize,
        next: usize,
        pushed: u64,
        rows: DatasetParts,
        physics: Option<SimulatorStates>,
    ) -> Result<Self, DataError> {
        let held = rows.len();
        let invalid = |reason: String| Err(DataError::InvalidReplay { reason });
        if capacity == 0 || held > capacity || (held as u64) > pushed {
            return invalid(format!(
                "{held} rows, capacity {capacity}, {pushed} pushed do not fit together"
            ));
        }
        if next >= capacity.max(1) || (held < capacity && next != 0) {
            return invalid(format!(
                "next slot {next} with {held} of {capacity} rows held"
            ));
        }
        if let Some(columns) = &physics
            && (columns.qpos.len() != held * columns.nq
                || columns.qvel.len() != held * columns.nv
                || columns
                    .extras
                    .iter()
                    .any(|c| c.values.len() != held * c.width))
        {
            return invalid(format!("simulator states for other than {held} rows"));
        }
        let consistent = rows.observations.len() == held * rows.obs_dim
            && rows.next_observations.len() == held * rows.obs_dim
            && rows.actions.len() == held * rows.act_dim
            && rows.terminals.len() == held
            && rows.timeouts.len() == held;
        if !consistent {
            return invalid("columns of different lengths".to_string());
        }
        Ok(Self {
            capacity,
            next,
            pushed,
            rows,
            physics,
        })
    }
}

impl TransitionRows for ReplayBuffer {
    fn row_count(&self) -> usize {
        self.rows.len()
    }

    fn dims(&self) -> (usize, usize) {
        (self.rows.obs_dim, self.rows.act_dim)
    }

    fn observation_row(&self, i: usize) -> &[f32] {
        self.rows.observation(i)
    }

    fn action_row(&self, i: usize) -> &[f32] {
        self.rows.action(i)
    }

    fn next_observation_row(&self, i: usize) -> &[f32] {
        self.rows.next_observation(i)
    }

    fn reward_at(&self, i: usize) -> f32 {
        self.rows.rewards[i]
    }

    fn terminal_at(&self, i: usize) -> bool {
        self.rows.terminals[i]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Dataset;
    use crate::rng::seeded;

    /// Transition `i` of a made-up stream: s = (i, −i), a = ±1 by parity, r = i, s′ = s + 0.5,
    /// terminal every 7th, timeout every 5th.
    fn push_rows(buffer: &mut ReplayBuffer, range: std::ops::Range<usize>) {
        for i in range {
            let v = i as f32;
            let action = [if i % 2 == 0 { -1.0 } else { 1.0 }];
            let qpos = [v as f64; 2];
            let qvel = [-(v as f64)];
            let extras = [("goal", vec![10.0 * v as f64, 1.0])];
            buffer.push(&Transition {
                observation: &[v, -v],
                action: &action,
                reward: v,
                next_observation: &[v + 0.5, -v + 0.5],
                terminal: i % 7 == 6,
                timeout: i % 5 == 4,
                physics: buffer.physics.as_ref().map(|p| StateRow {
                    qpos: &qpos,
                    qvel: &qvel,
                    extras: &extras[..p.extras.len()],
                }),
            });
        }
    }

    #[test]
    fn ring_overwrites_the_oldest_transition_once_full() {
        let mut buffer = ReplayBuffer::new(2, 1, 4).unwrap();
        push_rows(&mut buffer, 0..3);
        assert_eq!((buffer.len(), buffer.total_pushed()), (3, 3));
        push_rows(&mut buffer, 3..10);
        assert_eq!((buffer.len(), buffer.total_pushed()), (4, 10));
        let (parts, physics) = buffer.to_parts();
        assert!(physics.is_none());
        assert_eq!(parts.rewards, vec![6.0, 7.0, 8.0, 9.0], "oldest first");
        assert_eq!(
            parts.observations,
            vec![6.0, -6.0, 7.0, -7.0, 8.0, -8.0, 9.0, -9.0]
        );
        assert_eq!(parts.next_observation(0), &[6.5, -5.5]);
        assert_eq!(parts.actions, vec![-1.0, 1.0, -1.0, 1.0]);
        assert_eq!(parts.terminals, vec![true, false, false, false]);
        assert_eq!(parts.timeouts, vec![false, false, false, true]);
        assert_eq!(parts.len(), 4);
    }

    #[test]
    fn sampling_draws_what_the_dataset_of_the_same_rows_draws() {
        let mut buffer = ReplayBuffer::new(2, 1, 100).unwrap();
        push_rows(&mut buffer, 0..60);
        let dataset = Dataset::new(buffer.to_parts().0).unwrap();
        let (mut from_buffer, mut from_dataset) = (Batch::new(32, 2, 1), Batch::new(32, 2, 1));
        let (mut rng_buffer, mut rng_dataset) = (seeded(5), seeded(5));
        for _ in 0..3 {
            buffer.sample_into(&mut rng_buffer, &mut from_buffer);
            dataset.sample_into(&mut rng_dataset, &mut from_dataset);
            assert_eq!(from_buffer, from_dataset);
        }
        assert!(from_buffer.not_done.contains(&0.0) && from_buffer.not_done.contains(&1.0));
    }

    #[test]
    fn a_full_ring_samples_only_held_rows_with_their_own_fields() {
        let mut buffer = ReplayBuffer::new(2, 1, 8).unwrap();
        push_rows(&mut buffer, 0..21);
        let mut batch = Batch::new(256, 2, 1);
        buffer.sample_into(&mut seeded(1), &mut batch);
        for slot in 0..batch.size {
            let r = batch.rewards[slot];
            assert!((13.0..=20.0).contains(&r), "row {r} was overwritten");
            assert_eq!(batch.observations[2 * slot], r);
            assert_eq!(batch.next_observations[2 * slot + 1], -r + 0.5);
            let terminal = (r as usize) % 7 == 6;
            assert_eq!(batch.not_done[slot], if terminal { 0.0 } else { 1.0 });
        }
    }

    #[test]
    fn physics_columns_stay_with_their_rows() {
        let columns = SimulatorStates::empty(2, 1).with_extras([("goal", 2)]);
        let mut buffer = ReplayBuffer::new(2, 1, 3).unwrap().with_physics(columns);
        push_rows(&mut buffer, 0..5);
        let (parts, physics) = buffer.to_parts();
        let physics = physics.expect("kept");
        assert_eq!(parts.rewards, vec![2.0, 3.0, 4.0]);
        assert_eq!(physics.len(), 3);
        assert_eq!(physics.qpos, vec![2.0, 2.0, 3.0, 3.0, 4.0, 4.0]);
        assert_eq!(physics.qvel, vec![-2.0, -3.0, -4.0]);
        assert_eq!(physics.extras[0].name, "goal");
        assert_eq!(
            physics.extras[0].values,
            vec![20.0, 1.0, 30.0, 1.0, 40.0, 1.0]
        );
    }

    #[test]
    fn the_newest_rows_come_oldest_first_with_their_states_even_across_the_ring_seam() {
        let columns = SimulatorStates::empty(2, 1).with_extras([("goal", 2)]);
        let mut buffer = ReplayBuffer::new(2, 1, 5).unwrap().with_physics(columns);
        push_rows(&mut buffer, 0..8);
        let newest = buffer.newest(3);
        assert_eq!(
            (newest.len(), newest.capacity(), newest.total_pushed()),
            (3, 3, 3)
        );
        let (parts, physics) = newest.to_parts();
        assert_eq!(parts.rewards, vec![5.0, 6.0, 7.0]);
        assert_eq!(parts.observations, vec![5.0, -5.0, 6.0, -6.0, 7.0, -7.0]);
        assert_eq!(parts.next_observation(2), &[7.5, -6.5]);
        assert_eq!(parts.actions, vec![1.0, -1.0, 1.0]);
        assert_eq!(parts.terminals, vec![false, true, false]);
        assert_eq!(parts.timeouts, vec![false, false, false]);
        let physics = physics.expect("kept");
        assert_eq!(physics.qvel, vec![-5.0, -6.0, -7.0]);
        assert_eq!(
            physics.extras[0].values,
            vec![50.0, 1.0, 60.0, 1.0, 70.0, 1.0]
        );
        let (all, _) = buffer.newest(99).to_parts();
        assert_eq!(
            all.rewards,
            vec![3.0, 4.0, 5.0, 6.0, 7.0],
            "asking for more gives all"
        );
        let (straddling, physics) = buffer.newest(4).to_parts();
        assert_eq!(
            straddling.rewards,
            vec![4.0, 5.0, 6.0, 7.0],
            "slots 4, 0, 1, 2"
        );
        assert_eq!(straddling.next_observation(0), &[4.5, -3.5]);
        assert_eq!(
            physics.expect("kept").qpos,
            vec![4.0, 4.0, 5.0, 5.0, 6.0, 6.0, 7.0, 7.0]
        );
        let mut filling = ReplayBuffer::new(2, 1, 10).unwrap();
        push_rows(&mut filling, 0..4);
        assert_eq!(filling.newest(2).to_parts().0.rewards, vec![2.0, 3.0]);
        assert!(filling.newest(0).is_empty());
    }

    #[test]
    fn zero_sizes_are_errors() {
        assert!(matches!(
            ReplayBuffer::new(2, 1, 0),
            Err(DataError::ZeroCapacity)
        ));
        assert!(matches!(
            ReplayBuffer::new(0, 1, 5),
            Err(DataError::ZeroDimension { field: "obs_dim" })
        ));
    }
}
