//! A clock an algorithm marks the phases of its `update` on (target, critics, actor, a*
//! selection, Adam, ...), for `peerrl bench --profile`.
//!
//! Switched off, which is how every algorithm is built, a mark is one branch on a flag: no
//! clock is read and nothing is counted. Switched on, each mark ends the phase that ran since
//! the previous one, adding its wall time and its matrix products' multiply-adds (from
//! [`crate::nn::multiply_adds_counted`], which the owner of the clock turns on) to that phase's
//! total. The clock only records; whoever switched it on reads the totals.

use std::time::{Duration, Instant};

use crate::nn::multiply_adds_counted;

/// One phase's totals over the marked steps.
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseTotal {
    /// The phase, as the algorithm names it.
    pub name: &'static str,
    /// Wall time spent in it.
    pub time: Duration,
    /// Multiply-adds of its matrix products (2 FLOP each).
    pub multiply_adds: u64,
    /// How many times it ran.
    pub runs: u64,
}

/// Time and matmul work per named phase of an algorithm's updates; see the module docs.
#[derive(Clone, Debug, Default)]
pub struct PhaseClock {
    on: bool,
    /// When the running phase began, and the multiply-add tally then.
    started: Option<(Instant, u64)>,
    totals: Vec<PhaseTotal>,
}

impl PhaseClock {
    /// Starts or stops recording; the totals so far are kept.
    pub fn set_on(&mut self, on: bool) {
        self.on = on;
        self.started = None;
    }

    /// Whether marks are being recorded.
    pub fn is_on(&self) -> bool {
        self.on
    }

    /// The totals of every phase seen, in the order each first ran.
    pub fn totals(&self) -> &[PhaseTotal] {
        &self.totals
    }

    /// Begins a step: the next [`PhaseClock::lap`] ends its first phase.
    pub(crate) fn start(&mut self) {
        if self.on {
            self.started = Some((Instant::now(), multiply_adds_counted()));
        }
    }

    /// Ends the phase `name` that ran since [`PhaseClock::start`] or the previous lap.
    pub(crate) fn lap(&mut self, name: &'static str) {
        if !self.on {
            return;
        }
        let now = (Instant::now(), multiply_adds_counted());
        if let Some((since, counted)) = self.started.replace(now) {
            let index = match self.totals.iter().position(|t| t.name == name) {
                Some(index) => index,
                None => {
                    self.totals.push(PhaseTotal {
                        name,
                        time: Duration::ZERO,
                        multiply_adds: 0,
                        runs: 0,
                    });
                    self.totals.len() - 1
                }
            };
            let total = &mut self.totals[index];
            total.time += now.0 - since;
            total.multiply_adds += now.1.saturating_sub(counted);
            total.runs += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_off_clock_records_nothing_and_an_on_clock_adds_up_each_phase() {
        let mut clock = PhaseClock::default();
        clock.start();
        clock.lap("critic");
        assert!(clock.totals().is_empty());

        clock.set_on(true);
        for _ in 0..3 {
            clock.start();
            std::thread::sleep(Duration::from_millis(2));
            clock.lap("critic");
            clock.lap("actor");
        }
        // A lap without a started step is not a phase.
        clock.set_on(true);
        clock.lap("actor");
        let totals = clock.totals();
        assert_eq!(
            totals.iter().map(|t| (t.name, t.runs)).collect::<Vec<_>>(),
            [("critic", 3), ("actor", 3)]
        );
        assert!(totals[0].time >= Duration::from_millis(6));
        assert!(totals[1].time < totals[0].time);
    }
}
