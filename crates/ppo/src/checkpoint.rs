//! Checkpoints: the complete learner state in one safetensors file (format in README.md).
//!
//! Everything that influences the next iteration is saved (weights, log-std, Adam moments and
//! step, current adaptive learning rate, normaliser statistics, RNG position, per-env episode
//! accumulators, iteration, config), so a resumed run continues the same run bit for bit given
//! the same env state. A 64-bit FNV-1a checksum over all tensors detects corruption that would
//! otherwise load as silently wrong weights; any malformed input is a [`CheckpointError`].

use crate::config::PpoConfig;
use crate::learner::Ppo;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use std::collections::HashMap;
use std::path::Path;

pub const FORMAT: &str = "skate-ppo";
pub const FORMAT_VERSION: &str = "1";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint I/O on {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("not a readable safetensors file: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    #[error("checkpoint metadata key `{0}` is missing")]
    MissingMetadata(&'static str),
    #[error("checkpoint metadata `{key}` = {value:?} is invalid")]
    BadMetadata { key: &'static str, value: String },
    #[error("checkpoint format {found:?} is not {FORMAT} version {FORMAT_VERSION}")]
    WrongFormat { found: String },
    #[error("config stored in the checkpoint is invalid: {0}")]
    Config(String),
    #[error("tensor `{0}` is missing")]
    MissingTensor(String),
    #[error(
        "tensor `{name}` has dtype {found:?} shape {found_shape:?}, expected {expected:?} shape {expected_shape:?}"
    )]
    Shape {
        name: String,
        found: Dtype,
        found_shape: Vec<usize>,
        expected: Dtype,
        expected_shape: Vec<usize>,
    },
    #[error("checksum mismatch: file is corrupt (stored {stored:016x}, computed {computed:016x})")]
    Checksum { stored: u64, computed: u64 },
    #[error("cannot checkpoint between collect() and update(): the rollout buffer is not saved")]
    RolloutPending,
}

fn fnv1a(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= b as u64;
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

/// Checksum over (name, dtype, shape, data) of every tensor, in name order.
fn checksum<'a>(tensors: impl Iterator<Item = (&'a str, Dtype, &'a [usize], &'a [u8])>) -> u64 {
    let mut v: Vec<_> = tensors.collect();
    v.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for (name, dt, shape, data) in v {
        fnv1a(&mut h, name.as_bytes());
        fnv1a(&mut h, format!("{dt:?}{shape:?}").as_bytes());
        fnv1a(&mut h, data);
    }
    h
}

fn f32_bytes(x: &[f32]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}
fn f64_bytes(x: &[f64]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}
fn u64_bytes(x: &[u64]) -> Vec<u8> {
    x.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Metadata keys this crate writes itself.
const RESERVED: [&str; 13] = [
    "format",
    "format_version",
    "config",
    "obs_dim",
    "act_dim",
    "num_envs",
    "seed",
    "iteration",
    "learning_rate",
    "adam_step",
    "rng_stream",
    "rng_word_pos",
    "checksum",
];

/// The metadata of a checkpoint (this crate's keys and any extra ones), without loading it.
pub fn read_metadata(bytes: &[u8]) -> Result<HashMap<String, String>, CheckpointError> {
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    Ok(header.metadata().clone().unwrap_or_default())
}

impl Ppo {
    /// Serialise the learner state (see the crate README for the layout).
    pub fn to_bytes(&self) -> Result<Vec<u8>, CheckpointError> {
        self.to_bytes_with_metadata(&HashMap::new())
    }

    /// As [`Ppo::to_bytes`], with extra metadata entries (e.g. the caller's own run config),
    /// read back with [`read_metadata`]. Keys must not clash with this crate's own.
    pub fn to_bytes_with_metadata(
        &self,
        extra: &HashMap<String, String>,
    ) -> Result<Vec<u8>, CheckpointError> {
        if self.buf.ready {
            return Err(CheckpointError::RolloutPending);
        }
        let mut t: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
        for (net, mlp) in [("actor", &self.actor), ("critic", &self.critic)] {
            for l in 0..mlp.num_layers() {
                let (w, b) = mlp.layer(l);
                let (i, o) = (mlp.sizes()[l], mlp.sizes()[l + 1]);
                t.push((
                    format!("{net}.{l}.weight"),
                    Dtype::F32,
                    vec![i, o],
                    f32_bytes(w),
                ));
                t.push((format!("{net}.{l}.bias"), Dtype::F32, vec![o], f32_bytes(b)));
            }
        }
        t.push((
            "log_std".into(),
            Dtype::F32,
            vec![self.act_dim],
            f32_bytes(&self.log_std),
        ));
        for (name, adam) in [
            ("actor", &self.adam_actor),
            ("critic", &self.adam_critic),
            ("log_std", &self.adam_log_std),
        ] {
            t.push((
                format!("adam.{name}.m"),
                Dtype::F32,
                vec![adam.len()],
                f32_bytes(&adam.m),
            ));
            t.push((
                format!("adam.{name}.v"),
                Dtype::F32,
                vec![adam.len()],
                f32_bytes(&adam.v),
            ));
        }
        t.push((
            "obs_norm.mean".into(),
            Dtype::F64,
            vec![self.obs_dim],
            f64_bytes(&self.obs_norm.mean),
        ));
        t.push((
            "obs_norm.var".into(),
            Dtype::F64,
            vec![self.obs_dim],
            f64_bytes(&self.obs_norm.var),
        ));
        t.push((
            "obs_norm.count".into(),
            Dtype::F64,
            vec![1],
            f64_bytes(&[self.obs_norm.count]),
        ));
        t.push((
            "episode.return".into(),
            Dtype::F64,
            vec![self.num_envs],
            f64_bytes(&self.ep_return),
        ));
        t.push((
            "episode.length".into(),
            Dtype::U64,
            vec![self.num_envs],
            u64_bytes(&self.ep_length),
        ));
        if !self.noise.is_empty() {
            t.push((
                "noise.state".into(),
                Dtype::F32,
                vec![self.num_envs, self.act_dim],
                f32_bytes(&self.noise),
            ));
        }
        t.push((
            "rng.seed".into(),
            Dtype::U8,
            vec![32],
            self.rng.get_seed().to_vec(),
        ));

        let sum = checksum(
            t.iter()
                .map(|(n, d, s, b)| (n.as_str(), *d, s.as_slice(), b.as_slice())),
        );
        let config = serde_json::to_string(&self.cfg).expect("config serialises to JSON");
        let meta: HashMap<String, String> = [
            ("format", FORMAT.to_string()),
            ("format_version", FORMAT_VERSION.to_string()),
            ("config", config),
            ("obs_dim", self.obs_dim.to_string()),
            ("act_dim", self.act_dim.to_string()),
            ("num_envs", self.num_envs.to_string()),
            ("seed", self.seed.to_string()),
            ("iteration", self.iteration.to_string()),
            ("learning_rate", self.lr.to_string()),
            ("adam_step", self.adam_actor.step.to_string()),
            ("rng_stream", self.rng.get_stream().to_string()),
            ("rng_word_pos", self.rng.get_word_pos().to_string()),
            ("checksum", format!("{sum:016x}")),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .chain(
            extra
                .iter()
                .filter(|(k, _)| !RESERVED.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone())),
        )
        .collect();
        let views: Vec<(String, TensorView<'_>)> = t
            .iter()
            .map(|(n, d, s, b)| TensorView::new(*d, s.clone(), b).map(|v| (n.clone(), v)))
            .collect::<Result<_, _>>()?;
        Ok(safetensors::serialize(views, Some(meta))?)
    }

    /// Write the checkpoint atomically (temp file + rename).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), CheckpointError> {
        self.save_with_metadata(path, &HashMap::new())
    }

    /// As [`Ppo::save`], with extra metadata entries.
    pub fn save_with_metadata(
        &self,
        path: impl AsRef<Path>,
        extra: &HashMap<String, String>,
    ) -> Result<(), CheckpointError> {
        let path = path.as_ref();
        let bytes = self.to_bytes_with_metadata(extra)?;
        let io = |source| CheckpointError::Io {
            path: path.display().to_string(),
            source,
        };
        let tmp = path.with_extension("safetensors.tmp");
        std::fs::write(&tmp, &bytes).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)?;
        Ok(())
    }

    pub fn load(path: impl AsRef<Path>) -> Result<Ppo, CheckpointError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ppo::from_bytes(&bytes)
    }

    /// Rebuild a learner from [`Ppo::to_bytes`] output; every malformed input is an error.
    pub fn from_bytes(bytes: &[u8]) -> Result<Ppo, CheckpointError> {
        let st = SafeTensors::deserialize(bytes)?;
        let (_, header) = SafeTensors::read_metadata(bytes)?;
        let empty = HashMap::new();
        let meta = header.metadata().as_ref().unwrap_or(&empty);
        let get = |k: &'static str| meta.get(k).ok_or(CheckpointError::MissingMetadata(k));
        fn parse<T: std::str::FromStr>(k: &'static str, v: &str) -> Result<T, CheckpointError> {
            v.parse().map_err(|_| CheckpointError::BadMetadata {
                key: k,
                value: v.to_string(),
            })
        }
        let format = get("format")?;
        let version = get("format_version")?;
        if format != FORMAT || version != FORMAT_VERSION {
            return Err(CheckpointError::WrongFormat {
                found: format!("{format} v{version}"),
            });
        }
        let stored_sum = u64::from_str_radix(get("checksum")?, 16).map_err(|_| {
            CheckpointError::BadMetadata {
                key: "checksum",
                value: meta["checksum"].clone(),
            }
        })?;
        let all = st.tensors();
        let computed = checksum(
            all.iter()
                .map(|(n, v)| (n.as_str(), v.dtype(), v.shape(), v.data())),
        );
        if computed != stored_sum {
            return Err(CheckpointError::Checksum {
                stored: stored_sum,
                computed,
            });
        }

        let cfg: PpoConfig = serde_json::from_str(get("config")?)
            .map_err(|e| CheckpointError::Config(e.to_string()))?;
        let obs_dim: usize = parse("obs_dim", get("obs_dim")?)?;
        let act_dim: usize = parse("act_dim", get("act_dim")?)?;
        let num_envs: usize = parse("num_envs", get("num_envs")?)?;
        let seed: u64 = parse("seed", get("seed")?)?;
        let iteration: u64 = parse("iteration", get("iteration")?)?;
        let lr: f32 = parse("learning_rate", get("learning_rate")?)?;
        let adam_step: u64 = parse("adam_step", get("adam_step")?)?;
        let rng_stream: u64 = parse("rng_stream", get("rng_stream")?)?;
        let rng_word_pos: u128 = parse("rng_word_pos", get("rng_word_pos")?)?;
        if !(lr.is_finite() && lr > 0.0) {
            return Err(CheckpointError::BadMetadata {
                key: "learning_rate",
                value: lr.to_string(),
            });
        }
        // Guard against absurd sizes before allocating networks for them.
        if obs_dim > 1 << 20 || act_dim > 1 << 20 || num_envs > 1 << 24 {
            return Err(CheckpointError::BadMetadata {
                key: "obs_dim/act_dim/num_envs",
                value: format!("{obs_dim}/{act_dim}/{num_envs}"),
            });
        }
        let mut ppo = Ppo::new(cfg, obs_dim, act_dim, num_envs, seed)
            .map_err(|e| CheckpointError::Config(e.to_string()))?;

        let tensor = |name: &str, dt: Dtype, shape: &[usize]| -> Result<&[u8], CheckpointError> {
            let v = st
                .tensor(name)
                .map_err(|_| CheckpointError::MissingTensor(name.to_string()))?;
            if v.dtype() != dt || v.shape() != shape {
                return Err(CheckpointError::Shape {
                    name: name.to_string(),
                    found: v.dtype(),
                    found_shape: v.shape().to_vec(),
                    expected: dt,
                    expected_shape: shape.to_vec(),
                });
            }
            Ok(v.data())
        };
        let f32s = |name: &str, shape: &[usize]| -> Result<Vec<f32>, CheckpointError> {
            Ok(tensor(name, Dtype::F32, shape)?
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        };
        let f64s = |name: &str, shape: &[usize]| -> Result<Vec<f64>, CheckpointError> {
            Ok(tensor(name, Dtype::F64, shape)?
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("chunk of 8")))
                .collect())
        };

        for (net, mlp) in [("actor", &mut ppo.actor), ("critic", &mut ppo.critic)] {
            for l in 0..mlp.num_layers() {
                let (i, o) = (mlp.sizes()[l], mlp.sizes()[l + 1]);
                let w = f32s(&format!("{net}.{l}.weight"), &[i, o])?;
                let b = f32s(&format!("{net}.{l}.bias"), &[o])?;
                let (wd, bd) = mlp.layer_mut(l);
                wd.copy_from_slice(&w);
                bd.copy_from_slice(&b);
            }
            let extra = format!("{net}.{}.weight", mlp.num_layers());
            if st.tensor(&extra).is_ok() {
                return Err(CheckpointError::Config(format!(
                    "checkpoint has more {net} layers than its config ({extra})"
                )));
            }
        }
        ppo.log_std = f32s("log_std", &[act_dim])?;
        for (name, adam) in [
            ("actor", &mut ppo.adam_actor),
            ("critic", &mut ppo.adam_critic),
            ("log_std", &mut ppo.adam_log_std),
        ] {
            let n = adam.len();
            adam.m = f32s(&format!("adam.{name}.m"), &[n])?;
            adam.v = f32s(&format!("adam.{name}.v"), &[n])?;
            adam.step = adam_step;
        }
        let mean = f64s("obs_norm.mean", &[obs_dim])?;
        let var = f64s("obs_norm.var", &[obs_dim])?;
        let count = f64s("obs_norm.count", &[1])?[0];
        if var.iter().any(|v| !(v.is_finite() && *v >= 0.0))
            || mean.iter().any(|m| !m.is_finite())
            || !count.is_finite()
            || count < 0.0
        {
            return Err(CheckpointError::BadMetadata {
                key: "obs_norm",
                value: "non-finite or negative statistics".into(),
            });
        }
        ppo.obs_norm.set_state(mean, var, count);
        // Optional: present only when the run uses correlated exploration noise.
        if st.tensor("noise.state").is_ok() {
            ppo.noise = f32s("noise.state", &[num_envs, act_dim])?;
        }
        ppo.ep_return = f64s("episode.return", &[num_envs])?;
        ppo.ep_length = tensor("episode.length", Dtype::U64, &[num_envs])?
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().expect("chunk of 8")))
            .collect();
        let seed_bytes: [u8; 32] = tensor("rng.seed", Dtype::U8, &[32])?
            .try_into()
            .expect("shape checked");
        let mut rng = ChaCha8Rng::from_seed(seed_bytes);
        rng.set_stream(rng_stream);
        rng.set_word_pos(rng_word_pos);
        ppo.rng = rng;
        ppo.lr = lr;
        ppo.iteration = iteration;
        Ok(ppo)
    }
}
