//! What machine a run ran on, recorded beside its wall clock.
//!
//! The same config, seed and binary have trained in 854 s on one host of this project's 2-core
//! machine kind and in 1,458 s on another (docs/results.md, sessions 18-19): the PPO update's
//! matrix products run at very different speeds on different CPUs. A wall clock without the CPU
//! it was measured on cannot be compared, so `summary.json` and `skate-train bench` carry it.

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
        };
        let mut v = serde_json::to_value(&summary).unwrap();
        assert!(v["host"]["cores"].as_u64().unwrap() >= 1);
        v.as_object_mut().unwrap().remove("host");
        let old: crate::TrainSummary = serde_json::from_value(v).unwrap();
        assert_eq!(old.host, Host::default());
        assert_eq!(old.env_steps, 60);
    }
}
