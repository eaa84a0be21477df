//! How far PIC's a* moves between two selections for the same state: a fixed probe set of
//! dataset states whose a* is chosen again at every log row, and compared with the choice at
//! the row before.
//!
//! An update chooses a* only for its batch, and a state comes back into a batch after about
//! dataset size / batch size steps, so the probe chooses for states of its own: `PROBE_STATES`
//! rows spread evenly over the dataset, scored by every critic (see
//! [`Algorithm::a_star_rows`]). It logs `a_star_moved`, the share of probe states whose a* is
//! another candidate than at the last row, and `a_star_shift`, the mean distance ‖a*_now −
//! a*_before‖ between the two actions. The choice at the last row travels in the checkpoint's
//! resume state, so a resumed run logs what the uninterrupted one does.

use crate::algos::Algorithm;
use crate::data::{Batch, Dataset};

/// How many dataset states the probe follows (all of them in a smaller dataset).
pub const PROBE_STATES: usize = 1024;

/// The probe states and their a* at the last log row.
pub struct AStarProbe {
    batch: Batch,
    /// The row whose action was a* for each probe state at the last selection; empty before
    /// the first one.
    last: Vec<u32>,
}

impl AStarProbe {
    /// The probe of `data` (observations as the algorithm sees them), with `last` the choice
    /// a resumed run saved (empty for a new run).
    pub fn new(data: &Dataset, last: Vec<u32>) -> Self {
        let rows = data.len();
        let count = PROBE_STATES.min(rows);
        let indices: Vec<usize> = (0..count).map(|i| i * rows / count).collect();
        let mut batch = Batch::new(count, data.obs_dim(), data.act_dim());
        data.gather_into(&indices, &mut batch);
        AStarProbe { batch, last }
    }

    /// Chooses a* for the probe states anew. With an earlier choice on record, returns
    /// `a_star_moved` and `a_star_shift` since it (the actions read from `data`); `None` for an
    /// algorithm without PIC and at the first choice.
    pub fn select(
        &mut self,
        algorithm: &mut dyn Algorithm,
        data: &Dataset,
    ) -> Option<[(&'static str, f64); 2]> {
        let now = algorithm.a_star_rows(&self.batch)?;
        let last = std::mem::replace(&mut self.last, now);
        if last.len() != self.last.len() {
            return None;
        }
        let action = |row: u32| data.action(row as usize);
        let (mut moved, mut shift) = (0usize, 0.0f64);
        for (&before, &after) in last.iter().zip(&self.last) {
            if before != after {
                moved += 1;
                let squared: f64 = action(before)
                    .iter()
                    .zip(action(after))
                    .map(|(&x, &y)| f64::from(x - y).powi(2))
                    .sum();
                shift += squared.sqrt();
            }
        }
        let count = self.last.len() as f64;
        Some([
            ("a_star_moved", moved as f64 / count),
            ("a_star_shift", shift / count),
        ])
    }

    /// The choice at the last selection, for the resume state.
    pub fn last(&self) -> &[u32] {
        &self.last
    }
}
