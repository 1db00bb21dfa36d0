//! Link faults between the companion computer and the flight controller, in simulated time.
//!
//! The bench runs in sim time, so the model takes it explicitly: each message offered at
//! sim time `t` is either lost or given a sim-time delivery instant; the bridge holds it until
//! the bench's clock reaches that instant. Random draws come from a ChaCha8 RNG seeded by the
//! run, and are made only for messages offered while a random fault is active, so a run is
//! repeatable and adding a fault window late in a scene does not change what happens before it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What goes wrong, and when (sim time, µs; `end_us = None`: until the end of the run).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultWindow {
    pub start_us: u64,
    pub end_us: Option<u64>,
    pub kind: FaultKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// Extra transport delay, `latency_s ± jitter_s` (uniform).
    Latency { latency_s: f64, jitter_s: f64 },
    /// Each message is lost with this probability.
    Loss { probability: f64 },
    /// Nothing gets through.
    Blackout,
}

impl FaultWindow {
    fn active(&self, t_us: u64) -> bool {
        t_us >= self.start_us && self.end_us.is_none_or(|e| t_us < e)
    }
}

/// The fate of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// Deliver once the sim clock reaches this instant, µs.
    DeliverAt(u64),
    /// Dropped by a loss fault.
    Lost,
    /// Dropped by a blackout.
    Blackout,
}

/// The seeded fault model of one link direction (companion → flight controller).
#[derive(Debug, Clone)]
pub struct LinkFaults {
    base_latency_us: u64,
    windows: Vec<FaultWindow>,
    rng: ChaCha8Rng,
    /// Delivery is in order (a TCP or serial link does not reorder): never earlier than this.
    last_delivery_us: u64,
}

impl LinkFaults {
    /// `base_latency_s`: the scene's `link.latency`, always present.
    pub fn new(seed: u64, base_latency_s: f64, windows: Vec<FaultWindow>) -> Self {
        LinkFaults {
            base_latency_us: secs_to_us(base_latency_s),
            windows,
            rng: ChaCha8Rng::seed_from_u64(seed),
            last_delivery_us: 0,
        }
    }

    /// A perfect link.
    pub fn none() -> Self {
        LinkFaults::new(0, 0.0, Vec::new())
    }

    /// Decide the fate of a message offered at sim time `now_us`.
    pub fn offer(&mut self, now_us: u64) -> Fate {
        let active: Vec<FaultWindow> = self
            .windows
            .iter()
            .copied()
            .filter(|w| w.active(now_us))
            .collect();
        if active.iter().any(|w| w.kind == FaultKind::Blackout) {
            return Fate::Blackout;
        }
        for w in &active {
            if let FaultKind::Loss { probability } = w.kind
                && self.rng.random::<f64>() < probability
            {
                return Fate::Lost;
            }
        }
        let mut delay_us = self.base_latency_us as f64;
        for w in &active {
            if let FaultKind::Latency {
                latency_s,
                jitter_s,
            } = w.kind
            {
                let jitter = if jitter_s > 0.0 {
                    self.rng.random_range(-jitter_s..=jitter_s)
                } else {
                    0.0
                };
                delay_us += ((latency_s + jitter) * 1e6).max(0.0);
            }
        }
        let at = (now_us + delay_us.round() as u64).max(self.last_delivery_us);
        self.last_delivery_us = at;
        Fate::DeliverAt(at)
    }
}

fn secs_to_us(s: f64) -> u64 {
    (s.max(0.0) * 1e6).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(seed: u64) -> LinkFaults {
        LinkFaults::new(
            seed,
            0.01,
            vec![
                FaultWindow {
                    start_us: 1_000_000,
                    end_us: Some(2_000_000),
                    kind: FaultKind::Loss { probability: 0.3 },
                },
                FaultWindow {
                    start_us: 3_000_000,
                    end_us: Some(4_000_000),
                    kind: FaultKind::Blackout,
                },
                FaultWindow {
                    start_us: 5_000_000,
                    end_us: None,
                    kind: FaultKind::Latency {
                        latency_s: 0.1,
                        jitter_s: 0.02,
                    },
                },
            ],
        )
    }

    fn fates(seed: u64) -> Vec<Fate> {
        let mut m = model(seed);
        (0..300).map(|i| m.offer(i * 20_000)).collect()
    }

    #[test]
    fn the_same_seed_gives_the_same_faults_and_another_seed_does_not() {
        assert_eq!(fates(7), fates(7));
        assert_ne!(fates(7), fates(8));
    }

    #[test]
    fn windows_apply_only_inside_them() {
        let f = fates(3);
        // Before any window: base latency only.
        assert_eq!(f[10], Fate::DeliverAt(10 * 20_000 + 10_000));
        // Loss window 1..2 s: about 30 % of 50 lost.
        let lost = f[50..100].iter().filter(|x| **x == Fate::Lost).count();
        assert!((5..=25).contains(&lost), "{lost}");
        assert!(f[100..150].iter().all(|x| matches!(x, Fate::DeliverAt(_))));
        // Blackout 3..4 s: everything.
        assert!(f[150..200].iter().all(|x| *x == Fate::Blackout));
        // Latency from 5 s: 10 ms + 100 ± 20 ms, in order.
        let mut last = 0;
        for (i, x) in f.iter().enumerate().skip(250) {
            let Fate::DeliverAt(at) = *x else {
                panic!("{x:?}")
            };
            let d = at - i as u64 * 20_000;
            assert!((90_000..=130_000).contains(&d), "{d}");
            assert!(at >= last);
            last = at;
        }
    }
}
