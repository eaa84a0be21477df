//! Gridworld: the four-action maze of the paper's Appendix E.1 (Figs. 1 and 5), and its dataset.
//!
//! The layout comes from a small text map, so other mazes are one string away. Each line is a
//! row of cells; the first line is the top row (largest y) and the last line is y = 0, so the
//! map reads as the picture looks. Cell characters: `.` free, `#` wall, `S` start, `G` goal
//! (both exactly once) and `D` the doorway (at most once), a free cell that marks where the
//! dataset drops every "move right" transition (the paper's green triangle). Surrounding
//! whitespace and blank lines are ignored. The default map is 9 × 9 with a wall down column
//! x = 4 whose only gap is D = (4, 4), start (0, 0) and goal (8, 8), so every route to the goal
//! leaves D by moving right.
//!
//! The observation is (x, y) as two floats. An action a ∈ [-1, 1]^2 picks the one of
//! Up (0, +1), Down (0, −1), Left (−1, 0) and Right (+1, 0) with the largest dot product with
//! a; ties go to the earlier in that order, so (0.5, 0.5) is Up and the zero action is Up.
//! A move into a wall or off the grid leaves the agent in place. Reaching the goal gives 1.0
//! and terminates with success; every other step gives 0. Episodes truncate at 256 steps.
//!
//! The dataset follows the paper: a uniformly random policy over the four moves (stored as
//! their unit vectors) acts for 3·10^5 steps, resetting after every termination or truncation;
//! the last 2·10^5 transitions are kept, minus every transition that moves right at D.

use rand::Rng as _;

use super::{Env, EnvError, Step};
use crate::data::DatasetParts;
use crate::rng;

/// The default map: 9 × 9, wall at x = 4 with the doorway D = (4, 4), start (0, 0), goal (8, 8).
pub const DEFAULT_GRID_MAP: &str = "
    ....#...G
    ....#....
    ....#....
    ....#....
    ....D....
    ....#....
    ....#....
    ....#....
    S...#....
";

/// Reward for reaching the goal.
pub const GRIDWORLD_GOAL_REWARD: f32 = 1.0;
/// Time limit of an episode.
pub const GRIDWORLD_MAX_EPISODE_STEPS: usize = 256;
/// Environment steps the behaviour policy takes for the paper's dataset.
pub const DEFAULT_TOTAL_STEPS: usize = 300_000;
/// Transitions kept from the end of those steps for the paper's dataset.
pub const DEFAULT_KEEP_LAST: usize = 200_000;

/// The four moves, in the order used for ties and for per-cell Q-values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Move {
    /// (0, +1).
    Up,
    /// (0, −1).
    Down,
    /// (−1, 0).
    Left,
    /// (+1, 0).
    Right,
}

impl Move {
    /// All moves, in tie-breaking order.
    pub const ALL: [Move; 4] = [Move::Up, Move::Down, Move::Left, Move::Right];

    /// The move as a unit vector (dx, dy); this is how dataset actions store it.
    pub fn unit_vector(self) -> [f32; 2] {
        match self {
            Move::Up => [0.0, 1.0],
            Move::Down => [0.0, -1.0],
            Move::Left => [-1.0, 0.0],
            Move::Right => [1.0, 0.0],
        }
    }

    /// The move whose unit vector has the largest dot product with `action`; ties (and NaN
    /// components, which compare false) go to the earliest move in [`Move::ALL`].
    ///
    /// # Panics
    ///
    /// Panics if `action` does not have exactly two components.
    pub fn from_action(action: &[f32]) -> Move {
        assert_eq!(action.len(), 2, "gridworld actions have two components");
        let dot = |m: Move| {
            let [dx, dy] = m.unit_vector();
            dx * action[0] + dy * action[1]
        };
        let mut best = Move::ALL[0];
        for m in &Move::ALL[1..] {
            if dot(*m) > dot(best) {
                best = *m;
            }
        }
        best
    }
}

/// A parsed grid map (see the module documentation for the format).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GridLayout {
    width: usize,
    height: usize,
    /// Row-major by y then x: index `y * width + x`.
    walls: Vec<bool>,
    start: (usize, usize),
    goal: (usize, usize),
    doorway: Option<(usize, usize)>,
}

impl GridLayout {
    /// Parse a map; errors name the line and column of the problem.
    pub fn parse(map: &str) -> Result<Self, EnvError> {
        let rows: Vec<(usize, &str)> = map
            .lines()
            .enumerate()
            .map(|(i, line)| (i + 1, line.trim()))
            .filter(|(_, line)| !line.is_empty())
            .collect();
        let Some(&(_, first_row)) = rows.first() else {
            return Err(EnvError::EmptyMap);
        };
        let width = first_row.chars().count();
        let height = rows.len();
        let mut walls = vec![false; width * height];
        let (mut start, mut goal, mut doorway) = (None, None, None);
        for (row_index, &(line, text)) in rows.iter().enumerate() {
            let len = text.chars().count();
            if len != width {
                return Err(EnvError::RaggedRow {
                    line,
                    len,
                    expected: width,
                });
            }
            let y = height - 1 - row_index;
            for (x, found) in text.chars().enumerate() {
                let unique_slot = match found {
                    '.' => None,
                    '#' => {
                        walls[y * width + x] = true;
                        None
                    }
                    'S' => Some(&mut start),
                    'G' => Some(&mut goal),
                    'D' => Some(&mut doorway),
                    _ => {
                        return Err(EnvError::UnknownCell {
                            line,
                            column: x + 1,
                            found,
                        });
                    }
                };
                if let Some(slot) = unique_slot {
                    if let Some(first) = *slot {
                        return Err(EnvError::DuplicateCell {
                            cell: found,
                            first,
                            second: (x, y),
                        });
                    }
                    *slot = Some((x, y));
                }
            }
        }
        Ok(Self {
            width,
            height,
            walls,
            start: start.ok_or(EnvError::MissingCell { cell: 'S' })?,
            goal: goal.ok_or(EnvError::MissingCell { cell: 'G' })?,
            doorway,
        })
    }

    /// The paper's layout, [`DEFAULT_GRID_MAP`].
    ///
    /// # Panics
    ///
    /// Never in practice: the built-in map is valid, which a unit test checks.
    pub fn default_map() -> Self {
        Self::parse(DEFAULT_GRID_MAP).expect("the built-in gridworld map is valid")
    }

    /// Number of columns (x ranges over `0..width`).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows (y ranges over `0..height`).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The start cell (x, y).
    pub fn start(&self) -> (usize, usize) {
        self.start
    }

    /// The goal cell (x, y).
    pub fn goal(&self) -> (usize, usize) {
        self.goal
    }

    /// The doorway cell (x, y), where the dataset drops right moves, if the map marks one.
    pub fn doorway(&self) -> Option<(usize, usize)> {
        self.doorway
    }

    /// Whether (x, y) is a wall; false for free cells and for points outside the grid.
    pub fn is_wall(&self, x: usize, y: usize) -> bool {
        x < self.width && y < self.height && self.walls[self.cell_index(x, y)]
    }

    /// The index of cell (x, y) in row-major order by y then x: `y * width + x`.
    pub fn cell_index(&self, x: usize, y: usize) -> usize {
        y * self.width + x
    }

    /// Every cell (x, y), walls included, in row-major order by y then x, so the i-th cell has
    /// index `i` in per-cell arrays such as visitation counts.
    pub fn cells(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.height).flat_map(move |y| (0..self.width).map(move |x| (x, y)))
    }

    /// The wall cells, in the order of [`GridLayout::cells`].
    pub fn walls(&self) -> Vec<(usize, usize)> {
        self.cells().filter(|&(x, y)| self.is_wall(x, y)).collect()
    }

    /// The cell reached from `from` by `step`: unchanged if the target is a wall or off-grid.
    fn moved(&self, from: (usize, usize), step: Move) -> (usize, usize) {
        let (x, y) = from;
        let target = match step {
            Move::Up => Some((x, y + 1)),
            Move::Down => y.checked_sub(1).map(|y| (x, y)),
            Move::Left => x.checked_sub(1).map(|x| (x, y)),
            Move::Right => Some((x + 1, y)),
        };
        match target {
            Some((tx, ty)) if tx < self.width && ty < self.height && !self.is_wall(tx, ty) => {
                (tx, ty)
            }
            _ => from,
        }
    }
}

/// The gridworld environment (see the module documentation).
#[derive(Debug, Clone)]
pub struct Gridworld {
    layout: GridLayout,
    position: (usize, usize),
    steps: usize,
}

impl Gridworld {
    /// A gridworld on `layout`, at its start cell.
    pub fn new(layout: GridLayout) -> Self {
        let position = layout.start;
        Self {
            layout,
            position,
            steps: 0,
        }
    }

    /// The layout.
    pub fn layout(&self) -> &GridLayout {
        &self.layout
    }

    /// The agent's current cell (x, y).
    pub fn position(&self) -> (usize, usize) {
        self.position
    }

    fn observation(&self) -> Vec<f32> {
        cell_observation(self.position)
    }
}

fn cell_observation((x, y): (usize, usize)) -> Vec<f32> {
    vec![x as f32, y as f32]
}

impl Env for Gridworld {
    fn obs_dim(&self) -> usize {
        2
    }

    fn act_dim(&self) -> usize {
        2
    }

    fn max_episode_steps(&self) -> usize {
        GRIDWORLD_MAX_EPISODE_STEPS
    }

    /// Gridworld always starts at S, so `seed` has no effect.
    fn reset(&mut self, _seed: u64) -> Vec<f32> {
        self.position = self.layout.start;
        self.steps = 0;
        self.observation()
    }

    /// # Panics
    ///
    /// Panics if `action` does not have exactly two components.
    fn step(&mut self, action: &[f32]) -> Step {
        self.position = self.layout.moved(self.position, Move::from_action(action));
        self.steps += 1;
        let reached_goal = self.position == self.layout.goal;
        Step {
            observation: self.observation(),
            reward: if reached_goal {
                GRIDWORLD_GOAL_REWARD
            } else {
                0.0
            },
            terminated: reached_goal,
            truncated: self.steps >= GRIDWORLD_MAX_EPISODE_STEPS,
            success: reached_goal,
        }
    }
}

/// The paper's gridworld dataset on `layout`: a uniformly random policy over the four moves,
/// seeded with `seed`, acts for `total_steps` steps back to back (resetting after each
/// termination or truncation; `timeouts` = truncated); the last `keep_last` transitions are
/// kept (all of them if there are fewer) and every transition that moves right at the doorway
/// is removed (none if the layout has no doorway). The final transition also gets `timeouts`
/// set if it is not terminal, because the data ends there mid-episode.
pub fn gridworld_dataset(
    layout: &GridLayout,
    seed: u64,
    total_steps: usize,
    keep_last: usize,
) -> DatasetParts {
    let mut rng = rng::seeded(seed);
    let mut env = Gridworld::new(layout.clone());
    let mut observation = env.reset(seed);
    let mut data = DatasetParts::empty(2, 2);
    let first_kept = total_steps.saturating_sub(keep_last);
    for t in 0..total_steps {
        let chosen = Move::ALL[rng.random_range(0..Move::ALL.len())];
        let action = chosen.unit_vector();
        let step = env.step(&action);
        let at_doorway = Some(observed_cell(&observation)) == layout.doorway;
        if t >= first_kept && !(at_doorway && chosen == Move::Right) {
            data.push(
                &observation,
                &action,
                step.reward,
                &step.observation,
                step.terminated,
                step.truncated,
            );
        }
        observation = if step.terminated || step.truncated {
            env.reset(seed)
        } else {
            step.observation
        };
    }
    if let (Some(timeout), Some(false)) = (data.timeouts.last_mut(), data.terminals.last()) {
        *timeout = true;
    }
    data
}

/// The cell of a gridworld observation; observations are exact small integers.
fn observed_cell(observation: &[f32]) -> (usize, usize) {
    (observation[0] as usize, observation[1] as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(position: (usize, usize)) -> Gridworld {
        let mut env = Gridworld::new(GridLayout::default_map());
        env.position = position;
        env
    }

    fn count_right_moves_at(data: &DatasetParts, cell: (usize, usize)) -> usize {
        (0..data.len())
            .filter(|&i| observed_cell(data.observation(i)) == cell && data.action(i) == [1.0, 0.0])
            .count()
    }

    #[test]
    fn default_map_is_the_papers_layout() {
        let layout = GridLayout::default_map();
        assert_eq!((layout.width(), layout.height()), (9, 9));
        assert_eq!(layout.start(), (0, 0));
        assert_eq!(layout.goal(), (8, 8));
        assert_eq!(layout.doorway(), Some((4, 4)));
        let expected_walls: Vec<(usize, usize)> =
            (0..9).filter(|&y| y != 4).map(|y| (4, y)).collect();
        assert_eq!(layout.walls(), expected_walls);
        assert!(!layout.is_wall(4, 4) && !layout.is_wall(9, 0));
        let cells: Vec<(usize, usize)> = layout.cells().collect();
        assert_eq!(cells.len(), 81);
        assert_eq!(layout.cell_index(cells[10].0, cells[10].1), 10);
        assert_eq!(cells[10], (1, 1));
    }

    #[test]
    fn gridworld_wall_blocks_and_doorway_passes() {
        let right = Move::Right.unit_vector();
        let mut env = at((3, 3));
        assert_eq!(
            env.step(&right).observation,
            vec![3.0, 3.0],
            "wall at (4, 3)"
        );
        env.step(&Move::Up.unit_vector());
        assert_eq!(
            env.step(&right).observation,
            vec![4.0, 4.0],
            "into the doorway"
        );
        assert_eq!(
            env.step(&right).observation,
            vec![5.0, 4.0],
            "out of the doorway"
        );
        let mut env = at((0, 0));
        assert_eq!(
            env.step(&Move::Left.unit_vector()).observation,
            vec![0.0, 0.0]
        );
        assert_eq!(
            env.step(&Move::Down.unit_vector()).observation,
            vec![0.0, 0.0]
        );
        let mut env = at((8, 8));
        assert_eq!(
            env.step(&Move::Up.unit_vector()).observation,
            vec![8.0, 8.0]
        );
    }

    #[test]
    fn gridworld_action_maps_to_largest_dot_product() {
        let cases: [([f32; 2], Move); 10] = [
            ([0.3, 0.9], Move::Up),
            ([0.3, -0.9], Move::Down),
            ([-0.9, 0.3], Move::Left),
            ([0.9, -0.3], Move::Right),
            ([1.0, 0.0], Move::Right),
            ([0.5, 0.5], Move::Up),
            ([0.5, -0.5], Move::Down),
            ([-0.5, 0.5], Move::Up),
            ([-0.5, -0.5], Move::Down),
            ([0.0, 0.0], Move::Up),
        ];
        for (action, expected) in cases {
            assert_eq!(Move::from_action(&action), expected, "{action:?}");
        }
        for m in Move::ALL {
            assert_eq!(Move::from_action(&m.unit_vector()), m);
        }
    }

    #[test]
    fn gridworld_goal_rewards_one_and_terminates() {
        let mut env = at((8, 7));
        let step = env.step(&Move::Up.unit_vector());
        assert_eq!(step.observation, vec![8.0, 8.0]);
        assert_eq!(step.reward, 1.0);
        assert!(step.terminated && step.success && !step.truncated);
    }

    #[test]
    fn gridworld_truncates_at_256() {
        let mut env = Gridworld::new(GridLayout::default_map());
        assert_eq!(env.reset(0), vec![0.0, 0.0]);
        let left = Move::Left.unit_vector();
        let steps: Vec<Step> = (0..256).map(|_| env.step(&left)).collect();
        assert!(steps[..255].iter().all(|s| !s.truncated && s.reward == 0.0));
        assert!(steps[255].truncated && !steps[255].terminated);
    }

    #[test]
    fn gridworld_dataset_has_no_right_move_at_doorway() {
        let layout = GridLayout::default_map();
        let data = gridworld_dataset(&layout, 0, DEFAULT_TOTAL_STEPS, DEFAULT_KEEP_LAST);
        assert_eq!(count_right_moves_at(&data, (4, 4)), 0);
        // The same seed on the map without the doorway mark has identical dynamics, so it shows
        // exactly what was removed.
        let unmarked = GridLayout::parse(&DEFAULT_GRID_MAP.replace('D', ".")).unwrap();
        let full = gridworld_dataset(&unmarked, 0, DEFAULT_TOTAL_STEPS, DEFAULT_KEEP_LAST);
        assert_eq!(full.len(), DEFAULT_KEEP_LAST);
        let removed = count_right_moves_at(&full, (4, 4));
        assert!(removed > 0);
        assert_eq!(data.len() + removed, full.len());
        assert!(
            count_right_moves_at(&data, (3, 4)) > 0,
            "only the doorway is filtered"
        );
    }

    #[test]
    fn gridworld_dataset_is_reproducible_under_seed() {
        let layout = GridLayout::default_map();
        let first = gridworld_dataset(&layout, 11, 20_000, 10_000);
        assert_eq!(first, gridworld_dataset(&layout, 11, 20_000, 10_000));
        assert_ne!(first, gridworld_dataset(&layout, 12, 20_000, 10_000));
    }

    #[test]
    fn gridworld_dataset_transitions_follow_the_dynamics() {
        let layout = GridLayout::default_map();
        let data = gridworld_dataset(&layout, 5, 30_000, 20_000);
        for i in 0..data.len() {
            let mut env = at(observed_cell(data.observation(i)));
            let step = env.step(data.action(i));
            assert_eq!(step.observation, data.next_observation(i), "transition {i}");
            assert_eq!(step.reward, data.rewards[i]);
            assert_eq!(step.terminated, data.terminals[i]);
            // Consecutive transitions chain within an episode, except where a right move at
            // the doorway was removed between them.
            let ends_episode = data.terminals[i] || data.timeouts[i];
            let enters_doorway = Some(observed_cell(data.next_observation(i))) == layout.doorway();
            if i + 1 < data.len() && !ends_episode && !enters_doorway {
                assert_eq!(
                    data.next_observation(i),
                    data.observation(i + 1),
                    "transition {i}"
                );
            }
        }
        assert!(data.timeouts[data.len() - 1] || data.terminals[data.len() - 1]);
    }

    #[test]
    fn gridworld_dataset_has_goal_reaching_transitions() {
        let layout = GridLayout::default_map();
        let data = gridworld_dataset(&layout, 0, DEFAULT_TOTAL_STEPS, DEFAULT_KEEP_LAST);
        let goal_reaching: Vec<usize> = (0..data.len()).filter(|&i| data.terminals[i]).collect();
        assert!(!goal_reaching.is_empty());
        for &i in &goal_reaching {
            assert_eq!(data.next_observation(i), [8.0, 8.0]);
            assert_eq!(data.rewards[i], 1.0);
        }
        let total_reward: f32 = data.rewards.iter().sum();
        assert_eq!(total_reward, goal_reaching.len() as f32);
    }

    #[test]
    fn gridworld_layout_errors_are_clear() {
        let message = |map: &str| GridLayout::parse(map).unwrap_err().to_string();
        assert_eq!(
            message(""),
            "grid map is empty: it needs at least one row of cells"
        );
        assert_eq!(
            message("S..\n..\n..G"),
            "grid map line 2 has 2 cells but the first row has 3"
        );
        assert_eq!(
            message("S.x\n..G"),
            "grid map line 1, column 3: unknown cell `x` \
             (use `.` free, `#` wall, `S` start, `G` goal, `D` doorway)"
        );
        assert_eq!(
            message("...\n..G"),
            "grid map has no `S` cell; it needs exactly one"
        );
        assert_eq!(
            message("S..\n..."),
            "grid map has no `G` cell; it needs exactly one"
        );
        assert_eq!(
            message("S.S\n..G"),
            "grid map has more than one `S` cell: at (x, y) = (0, 1) and (2, 1)"
        );
        assert_eq!(
            message("SDD\n..G"),
            "grid map has more than one `D` cell: at (x, y) = (1, 1) and (2, 1)"
        );
    }

    #[test]
    fn small_map_parses_with_y_up() {
        let layout = GridLayout::parse("..G\n#..\nS..").unwrap();
        assert_eq!(
            (layout.start(), layout.goal(), layout.doorway()),
            ((0, 0), (2, 2), None)
        );
        assert!(layout.is_wall(0, 1));
    }
}
