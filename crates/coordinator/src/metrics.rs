//! Prometheus metrics, rendered by hand in the text exposition format (a handful of counters and
//! histograms do not justify a metrics framework). Trial counts by state are read from the
//! database at scrape time so they can never drift from the truth.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Upper bounds (seconds) of the latency histograms.
const BUCKETS: [f64; 14] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0,
];

#[derive(Default)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    sum: f64,
    count: u64,
}

impl Histogram {
    fn observe(&mut self, secs: f64) {
        for (i, b) in BUCKETS.iter().enumerate() {
            if secs <= *b {
                self.counts[i] += 1;
            }
        }
        self.sum += secs;
        self.count += 1;
    }
    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let sep = if labels.is_empty() { "" } else { "," };
        for (i, b) in BUCKETS.iter().enumerate() {
            let _ = writeln!(
                out,
                "{name}_bucket{{{labels}{sep}le=\"{b}\"}} {}",
                self.counts[i]
            );
        }
        let _ = writeln!(
            out,
            "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {}",
            self.count
        );
        let braces = if labels.is_empty() {
            String::new()
        } else {
            format!("{{{labels}}}")
        };
        let _ = writeln!(out, "{name}_sum{braces} {}", self.sum);
        let _ = writeln!(out, "{name}_count{braces} {}", self.count);
    }
}

/// Service-wide counters.
#[derive(Default)]
pub struct Metrics {
    pub leases_granted: AtomicU64,
    pub lease_expiries: AtomicU64,
    pub leases_released: AtomicU64,
    pub results_accepted: AtomicU64,
    pub results_duplicate: AtomicU64,
    pub results_fenced: AtomicU64,
    pub no_work: AtomicU64,
    pub proposals: AtomicU64,
    pub proposals_discarded: AtomicU64,
    pub write_batches: AtomicU64,
    pub write_commands: AtomicU64,
    proposal_seconds: Mutex<Histogram>,
    /// (route, method, status) -> latency histogram.
    requests: Mutex<BTreeMap<(String, String, u16), Histogram>>,
}

impl Metrics {
    pub fn observe_request(&self, route: &str, method: &str, status: u16, secs: f64) {
        if let Ok(mut m) = self.requests.lock() {
            m.entry((route.to_string(), method.to_string(), status))
                .or_default()
                .observe(secs);
        }
    }
    pub fn observe_proposal(&self, secs: f64) {
        self.proposals.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut h) = self.proposal_seconds.lock() {
            h.observe(secs);
        }
    }

    /// The exposition text; `trials` are (study state, trial state, count) rows and
    /// `running_leases` the number of live leases.
    pub fn render(&self, trials: &[(String, String, i64)], running_leases: i64) -> String {
        let mut out = String::new();
        let c = |out: &mut String, name: &str, help: &str, v: &AtomicU64| {
            let _ = writeln!(
                out,
                "# HELP {name} {help}\n# TYPE {name} counter\n{name} {}",
                v.load(Ordering::Relaxed)
            );
        };
        c(
            &mut out,
            "skate_leases_granted_total",
            "Leases handed to workers.",
            &self.leases_granted,
        );
        c(
            &mut out,
            "skate_lease_expiries_total",
            "Leases that expired without a heartbeat.",
            &self.lease_expiries,
        );
        c(
            &mut out,
            "skate_leases_released_total",
            "Leases handed back by workers.",
            &self.leases_released,
        );
        c(
            &mut out,
            "skate_results_accepted_total",
            "Results recorded as observations.",
            &self.results_accepted,
        );
        c(
            &mut out,
            "skate_results_duplicate_total",
            "Repeated result posts answered idempotently.",
            &self.results_duplicate,
        );
        c(
            &mut out,
            "skate_results_fenced_total",
            "Results refused because their lease was no longer valid.",
            &self.results_fenced,
        );
        c(
            &mut out,
            "skate_no_work_total",
            "Lease requests answered with no work.",
            &self.no_work,
        );
        c(
            &mut out,
            "skate_proposals_discarded_total",
            "Background proposals dropped because the study changed meanwhile.",
            &self.proposals_discarded,
        );
        c(
            &mut out,
            "skate_write_batches_total",
            "Transactions committed by the single writer.",
            &self.write_batches,
        );
        c(
            &mut out,
            "skate_write_commands_total",
            "Commands processed by the single writer.",
            &self.write_commands,
        );
        let _ = writeln!(
            out,
            "# HELP skate_trials Trials by state.\n# TYPE skate_trials gauge"
        );
        for (study_state, state, n) in trials {
            let _ = writeln!(
                out,
                "skate_trials{{study_state=\"{study_state}\",state=\"{state}\"}} {n}"
            );
        }
        let _ = writeln!(
            out,
            "# HELP skate_leases_active Live leases.\n# TYPE skate_leases_active gauge\nskate_leases_active {running_leases}"
        );
        let _ = writeln!(
            out,
            "# HELP skate_proposal_seconds Time to compute one optimizer proposal.\n# TYPE skate_proposal_seconds histogram"
        );
        if let Ok(h) = self.proposal_seconds.lock() {
            h.render(&mut out, "skate_proposal_seconds", "");
        }
        let _ = writeln!(
            out,
            "# HELP skate_http_request_seconds Request latency.\n# TYPE skate_http_request_seconds histogram"
        );
        if let Ok(m) = self.requests.lock() {
            for ((route, method, status), h) in m.iter() {
                h.render(
                    &mut out,
                    "skate_http_request_seconds",
                    &format!("route=\"{route}\",method=\"{method}\",status=\"{status}\""),
                );
            }
        }
        out
    }
}
