//! What machine a run ran on, recorded beside its wall clock.
//!
//! The same config, seed and binary have trained in 854 s on one host of this project's 2-core
//! machine kind and in 1,458 s on another (docs/benchmarks.md): the PPO update's
//! matrix products run at very different speeds on different CPUs. A wall clock without the CPU
//! it was measured on cannot be compared, so `summary.json` and `skate-train bench` carry it.
//!
//! Nor can one measured on a shared host: on a virtual machine the hypervisor may run other
//! guests on our cores, and the time it takes them ("steal") is lost to the run without showing
//! in any of its own timers (measured on one host: 2,040 end-to-end env steps/s in
//! `skate-train bench` with 35 % of the CPU time stolen, 4,402 an hour later with 1 %). [`CpuTimes`]
//! measures the share of the machine's CPU time that was stolen or idle over a span. A small
//! steal share does not make hosts alike: that same host at 1 % was still half as fast as
//! another of the same CPU kind.

use serde::{Deserialize, Serialize};

/// The CPU a run was measured on.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Host {
    /// `/proc/cpuinfo`'s model name with its family and model numbers where the kernel gives
    /// them (e.g. "AMD EPYC (family 25, model 17)"); the architecture elsewhere.
    pub cpu: String,
    /// Logical cores the process may use.
    pub cores: usize,
    /// Whether the CPU has AVX-512F, which selects gemm's wider matrix kernels at run time.
    pub avx512: bool,
}

impl Host {
    /// The machine this process runs on.
    pub fn current() -> Host {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|text| describe_cpu(&text))
            .unwrap_or_else(|| std::env::consts::ARCH.to_string());
        Host {
            cpu,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            avx512: has_avx512(),
        }
    }
}

impl std::fmt::Display for Host {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}, {} cores{}",
            self.cpu,
            self.cores,
            if self.avx512 { ", AVX-512" } else { "" }
        )
    }
}

/// The first processor's model name (and family / model) from the text of `/proc/cpuinfo`.
fn describe_cpu(cpuinfo: &str) -> Option<String> {
    let field = |key: &str| {
        cpuinfo
            .lines()
            .take_while(|l| !l.trim().is_empty())
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == key).then(|| v.trim().to_string())
            })
    };
    let name = field("model name")?;
    Some(match (field("cpu family"), field("model")) {
        (Some(family), Some(model)) => format!("{name} (family {family}, model {model})"),
        _ => name,
    })
}

/// The machine's cumulative CPU time counters (all cores, in the kernel's clock ticks), as
/// `/proc/stat`'s first line gives them. Linux only; elsewhere [`CpuTimes::now`] is `None`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CpuTimes {
    /// Every state together: user, nice, system, idle, iowait, irq, softirq, steal.
    total: u64,
    /// Idle and iowait: cores nothing wanted.
    idle: u64,
    /// Time the hypervisor gave our virtual cores to someone else.
    steal: u64,
}

/// Where the machine's CPU time went over a span of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CpuLoad {
    /// Share of all cores' time taken by the hypervisor for other guests (0 on bare metal).
    pub steal: f64,
    /// Share of all cores' time that was idle: what the run left unused.
    pub idle: f64,
}

impl CpuTimes {
    /// The counters now, or `None` where `/proc/stat` is missing or unreadable.
    pub fn now() -> Option<CpuTimes> {
        std::fs::read_to_string("/proc/stat")
            .ok()
            .and_then(|text| CpuTimes::parse(&text))
    }

    /// The aggregate `cpu` line of the text of `/proc/stat`.
    fn parse(stat: &str) -> Option<CpuTimes> {
        let line = stat.lines().next()?;
        let mut fields = line.split_whitespace();
        if fields.next()? != "cpu" {
            return None;
        }
        // user nice system idle iowait irq softirq steal (guest and guest_nice are already
        // counted in user and nice).
        let v: Vec<u64> = fields
            .take(8)
            .map(|f| f.parse().ok())
            .collect::<Option<_>>()?;
        if v.len() < 4 {
            return None;
        }
        let at = |i: usize| v.get(i).copied().unwrap_or(0);
        Some(CpuTimes {
            total: v.iter().sum(),
            idle: at(3) + at(4),
            steal: at(7),
        })
    }

    /// The shares of the time from `self` to now; `None` where the counters cannot be read
    /// (see [`CpuTimes::since`]).
    pub fn load_until_now(&self) -> Option<CpuLoad> {
        CpuTimes::now()?.since(self)
    }

    /// The shares of the time from `earlier` to `self`; `None` if no tick passed (or the
    /// counters went backwards, as they would across a reboot).
    pub fn since(&self, earlier: &CpuTimes) -> Option<CpuLoad> {
        let total = self.total.checked_sub(earlier.total).filter(|&t| t > 0)? as f64;
        let idle = self.idle.checked_sub(earlier.idle)? as f64;
        let steal = self.steal.checked_sub(earlier.steal)? as f64;
        Some(CpuLoad {
            steal: steal / total,
            idle: idle / total,
        })
    }
}

impl std::fmt::Display for CpuLoad {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.0} % of the CPU time stolen by the hypervisor, {:.0} % idle",
            100.0 * self.steal,
            100.0 * self.idle
        )
    }
}

#[cfg(target_arch = "x86_64")]
fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
}

#[cfg(not(target_arch = "x86_64"))]
fn has_avx512() -> bool {
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_processor_is_described_with_family_and_model() {
        let text = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 17\n\
                    model name\t: AMD EPYC\n\nprocessor\t: 1\nmodel name\t: other\n";
        assert_eq!(
            describe_cpu(text).as_deref(),
            Some("AMD EPYC (family 25, model 17)")
        );
        assert_eq!(
            describe_cpu("model name : Some CPU\n").as_deref(),
            Some("Some CPU")
        );
        assert_eq!(describe_cpu("processor : 0\n"), None);
    }

    #[test]
    fn cpu_load_is_the_share_of_stolen_and_idle_ticks() {
        let a = CpuTimes::parse("cpu  100 0 20 50 5 0 0 25 0 0\ncpu0 1 2 3 4\n").unwrap();
        let b = CpuTimes::parse("cpu  160 0 30 60 5 0 0 45 7 0\n").unwrap();
        let load = b.since(&a).unwrap();
        // 100 ticks passed: 60 user + 10 system + 10 idle + 20 steal.
        assert!((load.steal - 0.2).abs() < 1e-12, "{load:?}");
        assert!((load.idle - 0.1).abs() < 1e-12, "{load:?}");
        assert!(load.to_string().starts_with("20 % of the CPU time stolen"));
        // No time passed, or the counters went backwards: no figure rather than a NaN.
        assert_eq!(a.since(&a), None);
        assert_eq!(a.since(&b), None);
        // Kernels before 2.6.11 have no steal column; a line that is not the aggregate is no
        // figure.
        let old = CpuTimes::parse("cpu 10 0 5 5\n").unwrap();
        assert_eq!(old.steal, 0);
        assert_eq!(CpuTimes::parse("cpu0 1 2 3 4\n"), None);
        assert_eq!(CpuTimes::parse("cpu 1 x 3 4\n"), None);
        assert_eq!(CpuTimes::parse(""), None);
    }

    #[test]
    fn a_summary_written_before_the_host_field_still_reads() {
        let summary = crate::TrainSummary {
            j: 1.0,
            j_sem: 0.1,
            objective: crate::Objective {
                j: 1.0,
                sem: 0.1,
                steps: 10,
                envs: 2,
            },
            iterations: 3,
            env_steps: 60,
            wall_seconds: 2.0,
            checkpoint: "policy.safetensors".into(),
            metrics: "metrics.jsonl".into(),
            last: crate::IterationMetrics::default(),
            selection: None,
            averaging: None,
            host: Host::current(),
            cpu_load: Some(CpuLoad::default()),
        };
        let mut v = serde_json::to_value(&summary).unwrap();
        assert!(v["host"]["cores"].as_u64().unwrap() >= 1);
        v.as_object_mut().unwrap().remove("host");
        v.as_object_mut().unwrap().remove("cpu_load");
        let old: crate::TrainSummary = serde_json::from_value(v).unwrap();
        assert_eq!(old.host, Host::default());
        assert_eq!(old.cpu_load, None);
        assert_eq!(old.env_steps, 60);
    }
}
