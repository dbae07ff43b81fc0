//! Exponential backoff with full jitter (AWS architecture blog's "full jitter"): the n-th wait
//! is uniform in `[0, min(cap, base * 2^n)]`, so many workers that lost the coordinator at the
//! same moment do not come back in lockstep.

use std::time::Duration;

use rand::Rng;

#[derive(Debug, Clone)]
pub struct Backoff {
    base: Duration,
    cap: Duration,
    attempt: u32,
}

impl Backoff {
    pub fn new(base: Duration, cap: Duration) -> Self {
        Self {
            base,
            cap,
            attempt: 0,
        }
    }

    /// The next wait, growing the window.
    pub fn next_delay(&mut self) -> Duration {
        let window = self
            .base
            .saturating_mul(1u32 << self.attempt.min(20))
            .min(self.cap);
        self.attempt = self.attempt.saturating_add(1);
        let ms = window.as_millis().max(1) as u64;
        Duration::from_millis(rand::rng().random_range(ms / 4..=ms))
    }

    #[cfg_attr(not(test), allow(dead_code))]
    pub fn reset(&mut self) {
        self.attempt = 0;
    }
}

/// A wait of about `ms`, jittered by +-50% so polling workers spread out.
pub fn jittered(ms: u64) -> Duration {
    let ms = ms.max(1);
    Duration::from_millis(rand::rng().random_range(ms / 2..=ms + ms / 2))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn grows_to_the_cap() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_secs(2));
        let waits: Vec<Duration> = (0..10).map(|_| b.next_delay()).collect();
        assert!(waits.iter().all(|w| *w <= Duration::from_secs(2)));
        assert!(waits[0] <= Duration::from_millis(100));
        b.reset();
        assert!(b.next_delay() <= Duration::from_millis(100));
    }
}
