//! Lineworld: the one-dimensional corridor of the paper's Appendix E.2 (Fig. 6), and its four
//! datasets.
//!
//! Cells 0..=99; the agent starts at S = 0 and the goal is G = 99. The observation is the cell
//! index as one float. An action a ∈ [-1, 1] moves one cell right if a ≥ 0 and one cell left
//! otherwise (a NaN action counts as left, since it is not ≥ 0); moving left from 0 stays at 0.
//! Entering G gives +100 and terminates the episode with success; every other step gives 0.
//! Episodes truncate after 200 steps.
//!
//! The datasets are not collected by running a policy: the paper defines them by the share of
//! −1 and +1 actions in each state, so each one holds, for every non-goal cell s, exactly 100
//! one-step transitions from s whose actions are exactly −1.0 or +1.0 in the variant's ratio
//! (−1 : +1 = 1:9 easy, 1:1 random, 9:1 medium, 99:1 hard). In hard the goal cell also appears
//! as a state, with 100 transitions that take −1 to cell 98 and earn 0, as the paper says. The
//! datasets are therefore fixed: no randomness, no seed.
//!
//! Episode boundaries: the transitions are not consecutive steps of any episode, so each one is
//! marked as its own episode end. A transition into G is terminal; every other transition has
//! `timeouts` set instead, which ends its episode for episode-wise statistics (returns, episode
//! counts) without stopping bootstrapping, so value learning is unaffected.

use std::ops::RangeInclusive;

use super::{Env, Step};
use crate::data::DatasetParts;

/// Number of cells in the corridor.
pub const LINEWORLD_CELLS: usize = 100;
/// The start cell S.
pub const LINEWORLD_START: usize = 0;
/// The goal cell G.
pub const LINEWORLD_GOAL: usize = LINEWORLD_CELLS - 1;
/// Reward for entering the goal.
pub const LINEWORLD_GOAL_REWARD: f32 = 100.0;
/// Time limit of an episode.
pub const LINEWORLD_MAX_EPISODE_STEPS: usize = 200;
/// Transitions per state in every dataset.
pub const LINEWORLD_TRANSITIONS_PER_STATE: usize = 100;

/// Every cell of the corridor, from S to G, in the order plots show them.
pub fn lineworld_cells() -> RangeInclusive<usize> {
    LINEWORLD_START..=LINEWORLD_GOAL
}

/// The observation of `cell`.
pub fn lineworld_observation(cell: usize) -> Vec<f32> {
    vec![cell as f32]
}

/// The lineworld environment (see the module documentation).
#[derive(Debug, Clone, Default)]
pub struct Lineworld {
    cell: usize,
    steps: usize,
}

impl Lineworld {
    /// A lineworld at its start cell.
    pub fn new() -> Self {
        Self::default()
    }

    /// The agent's current cell.
    pub fn cell(&self) -> usize {
        self.cell
    }
}

/// The cell reached from `cell` with action value `action`.
fn move_from(cell: usize, action: f32) -> usize {
    if action >= 0.0 {
        (cell + 1).min(LINEWORLD_GOAL)
    } else {
        cell.saturating_sub(1)
    }
}

impl Env for Lineworld {
    fn obs_dim(&self) -> usize {
        1
    }

    fn act_dim(&self) -> usize {
        1
    }

    fn max_episode_steps(&self) -> usize {
        LINEWORLD_MAX_EPISODE_STEPS
    }

    /// Lineworld always starts at S, so `seed` has no effect.
    fn reset(&mut self, _seed: u64) -> Vec<f32> {
        self.cell = LINEWORLD_START;
        self.steps = 0;
        lineworld_observation(self.cell)
    }

    /// # Panics
    ///
    /// Panics if `action` does not have exactly one component.
    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(action.len(), 1, "lineworld actions have one component");
        self.cell = move_from(self.cell, action[0]);
        self.steps += 1;
        let reached_goal = self.cell == LINEWORLD_GOAL;
        Step {
            observation: lineworld_observation(self.cell),
            reward: if reached_goal {
                LINEWORLD_GOAL_REWARD
            } else {
                0.0
            },
            terminated: reached_goal,
            truncated: self.steps >= LINEWORLD_MAX_EPISODE_STEPS,
            success: reached_goal,
        }
    }
}

/// The four lineworld datasets of the paper, named by how hard they make finding the goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineworldVariant {
    /// −1 : +1 = 1 : 9 in every state.
    Easy,
    /// −1 : +1 = 1 : 1 in every state.
    Random,
    /// −1 : +1 = 9 : 1 in every state.
    Medium,
    /// −1 : +1 = 99 : 1 in every non-goal state; the goal state has only −1.
    Hard,
}

impl LineworldVariant {
    /// How many of a state's 100 transitions take −1 (the rest take +1).
    pub fn left_actions_per_state(self) -> usize {
        match self {
            LineworldVariant::Easy => 10,
            LineworldVariant::Random => 50,
            LineworldVariant::Medium => 90,
            LineworldVariant::Hard => 99,
        }
    }
}

/// The dataset of `variant` (see the module documentation for its exact contents and
/// episode marking). Transitions are ordered by state, −1 actions before +1 actions.
pub fn lineworld_dataset(variant: LineworldVariant) -> DatasetParts {
    let mut data = DatasetParts::empty(1, 1);
    let left_count = variant.left_actions_per_state();
    let mut push_from = |cell: usize, action: f32| {
        let next = move_from(cell, action);
        let terminal = next == LINEWORLD_GOAL;
        data.push(
            &lineworld_observation(cell),
            &[action],
            if terminal { LINEWORLD_GOAL_REWARD } else { 0.0 },
            &lineworld_observation(next),
            terminal,
            !terminal,
        );
    };
    for cell in LINEWORLD_START..LINEWORLD_GOAL {
        for i in 0..LINEWORLD_TRANSITIONS_PER_STATE {
            push_from(cell, if i < left_count { -1.0 } else { 1.0 });
        }
    }
    if variant == LineworldVariant::Hard {
        for _ in 0..LINEWORLD_TRANSITIONS_PER_STATE {
            push_from(LINEWORLD_GOAL, -1.0);
        }
    }
    data
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(env: &mut Lineworld, actions: &[f32]) -> Vec<Step> {
        actions.iter().map(|&a| env.step(&[a])).collect()
    }

    #[test]
    fn lineworld_moves_and_clamps_at_zero() {
        let mut env = Lineworld::new();
        assert_eq!(env.reset(3), vec![0.0]);
        let steps = run(&mut env, &[-1.0, -0.2, 0.0, 0.7, -0.5]);
        let cells: Vec<f32> = steps.iter().map(|s| s.observation[0]).collect();
        assert_eq!(cells, vec![0.0, 0.0, 1.0, 2.0, 1.0]);
        assert!(
            steps
                .iter()
                .all(|s| s.reward == 0.0 && !s.terminated && !s.truncated && !s.success)
        );
    }

    #[test]
    fn lineworld_goal_gives_100_and_terminates() {
        let mut env = Lineworld::new();
        env.reset(0);
        let steps = run(&mut env, &[1.0; 99]);
        let last = steps.last().unwrap();
        assert_eq!(last.observation, vec![99.0]);
        assert_eq!(last.reward, 100.0);
        assert!(last.terminated && last.success && !last.truncated);
        assert!(steps[..98].iter().all(|s| s.reward == 0.0 && !s.terminated));
    }

    #[test]
    fn lineworld_truncates_at_200() {
        let mut env = Lineworld::new();
        env.reset(0);
        let steps = run(&mut env, &[-1.0; 200]);
        assert!(steps[..199].iter().all(|s| !s.truncated));
        assert!(steps[199].truncated && !steps[199].terminated);
        env.reset(0);
        assert!(!env.step(&[1.0]).truncated, "reset restarts the step count");
    }

    #[test]
    fn lineworld_dataset_ratios_match_variant() {
        let expected_left = [
            (LineworldVariant::Easy, 10),
            (LineworldVariant::Random, 50),
            (LineworldVariant::Medium, 90),
            (LineworldVariant::Hard, 99),
        ];
        for (variant, left) in expected_left {
            let data = lineworld_dataset(variant);
            for cell in LINEWORLD_START..LINEWORLD_GOAL {
                let actions: Vec<f32> = (0..data.len())
                    .filter(|&i| data.observation(i)[0] == cell as f32)
                    .map(|i| data.action(i)[0])
                    .collect();
                assert_eq!(actions.len(), 100, "{variant:?} cell {cell}");
                let lefts = actions.iter().filter(|&&a| a == -1.0).count();
                let rights = actions.iter().filter(|&&a| a == 1.0).count();
                assert_eq!(
                    (lefts, rights),
                    (left, 100 - left),
                    "{variant:?} cell {cell}"
                );
            }
        }
    }

    #[test]
    fn lineworld_dataset_transitions_follow_the_dynamics() {
        let data = lineworld_dataset(LineworldVariant::Random);
        assert_eq!(data.len(), 99 * 100);
        for i in 0..data.len() {
            let (s, a, next) = (
                data.observation(i)[0],
                data.action(i)[0],
                data.next_observation(i)[0],
            );
            let mut env = Lineworld {
                cell: s as usize,
                steps: 0,
            };
            let step = env.step(&[a]);
            assert_eq!(step.observation[0], next);
            assert_eq!(step.reward, data.rewards[i]);
            assert_eq!(step.terminated, data.terminals[i]);
            assert_ne!(
                data.terminals[i], data.timeouts[i],
                "each transition ends one episode"
            );
        }
        assert_eq!(data.terminals.iter().filter(|&&t| t).count(), 50);
    }

    #[test]
    fn lineworld_hard_goal_state_has_only_left_action() {
        let data = lineworld_dataset(LineworldVariant::Hard);
        assert_eq!(data.len(), 100 * 100);
        let from_goal: Vec<usize> = (0..data.len())
            .filter(|&i| data.observation(i)[0] == 99.0)
            .collect();
        assert_eq!(from_goal.len(), 100);
        for i in from_goal {
            assert_eq!(data.action(i), &[-1.0]);
            assert_eq!(data.next_observation(i), &[98.0]);
            assert_eq!(data.rewards[i], 0.0);
            assert!(!data.terminals[i]);
        }
        for variant in [
            LineworldVariant::Easy,
            LineworldVariant::Random,
            LineworldVariant::Medium,
        ] {
            let data = lineworld_dataset(variant);
            assert!(
                (0..data.len()).all(|i| data.observation(i)[0] < 99.0),
                "{variant:?}"
            );
        }
    }

    #[test]
    fn lineworld_cells_run_from_start_to_goal() {
        let cells: Vec<usize> = lineworld_cells().collect();
        assert_eq!(cells.len(), LINEWORLD_CELLS);
        assert_eq!((cells[0], cells[99]), (0, 99));
    }
}
