//! The inverse model IM(q, Δp) → Δq: the network with its normalisation and provenance,
//! stored as safetensors with metadata.
//!
//! # File format
//! Tensors `layers.{i}.weight` (`[n_out, n_in]`, F32, row-major) and `layers.{i}.bias`
//! (`[n_out]`, F32). String metadata: `format` = `hpreach-inverse-model`, `format_version`,
//! `architecture` (comma-separated widths), `hidden_activation` = `relu`,
//! `output_activation` = `sigmoid`, `output_scale_rad`, `input_q_lower_rad`,
//! `input_q_upper_rad`, `input_dp_scale_m`, `dh` (JSON), `tool_tip_m` (JSON),
//! `resolution_deg`, `seed`, `method`, `git_revision`, `settings` (JSON), `train_s`,
//! `heldout_mean_mm`.

use std::collections::HashMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use hp_arm::{Arm, DhParams, Joints, Vector3};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::encoding::{Normalisation, ARCHITECTURE, INPUT_WIDTH, OUTPUT_WIDTH};
use crate::mlp::{Layer, Mlp, OneWorkspace};
use crate::LearnError;

const FORMAT: &str = "hpreach-inverse-model";
const FORMAT_VERSION: &str = "1";

/// Where a model came from: what it was trained for and how.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// Training method: "EMSSL" or "DRL".
    pub method: String,
    /// The kinematic model of the forward model it was trained with.
    pub dh: DhParams,
    /// Tool tip offset in the flange frame (m).
    pub tool_tip_m: [f64; 3],
    /// The joint resolution the training forward model executed on (degrees).
    pub resolution_deg: f64,
    /// Seed of the training run.
    pub seed: u64,
    /// Source revision of the code that trained it ("unknown" when not known).
    pub git_revision: String,
    /// The training settings, as JSON.
    pub settings_json: String,
    /// Wall time of the training (s).
    pub train_s: f64,
    /// Mean precision on the held-out set when it was saved (mm), if measured.
    pub heldout_mean_mm: Option<f64>,
}

impl ModelInfo {
    /// Provenance for a model trained with the forward model of `arm` on `resolution_deg`.
    pub fn new(method: &str, arm: &Arm, resolution_deg: f64, seed: u64) -> Self {
        let t = arm.tool().tip_offset();
        ModelInfo {
            method: method.to_string(),
            dh: *arm.dh(),
            tool_tip_m: [t.x, t.y, t.z],
            resolution_deg,
            seed,
            git_revision: git_revision(),
            settings_json: "{}".to_string(),
            train_s: 0.0,
            heldout_mean_mm: None,
        }
    }
}

/// The source revision: `HP_GIT_REVISION` at build time, else `git rev-parse HEAD` in the
/// source tree, else "unknown".
pub fn git_revision() -> String {
    if let Some(rev) = option_env!("HP_GIT_REVISION") {
        return rev.to_string();
    }
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".to_string())
}

/// The inverse model: network, normalisation, provenance.
#[derive(Debug, Clone)]
pub struct InverseModel {
    mlp: Mlp,
    norm: Normalisation,
    info: ModelInfo,
}

impl InverseModel {
    /// A model from a network of the code's architecture.
    ///
    /// # Errors
    /// [`LearnError::Mismatch`] when `mlp` does not have [`ARCHITECTURE`].
    pub fn new(mlp: Mlp, info: ModelInfo) -> Result<Self, LearnError> {
        if mlp.sizes() != ARCHITECTURE {
            return Err(LearnError::Mismatch {
                path: PathBuf::new(),
                field: "architecture",
                found: join(mlp.sizes()),
                expected: join(&ARCHITECTURE),
            });
        }
        Ok(InverseModel {
            mlp,
            norm: Normalisation::default(),
            info,
        })
    }

    /// The network.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// The network, for training.
    pub fn mlp_mut(&mut self) -> &mut Mlp {
        &mut self.mlp
    }

    /// The input/output normalisation.
    pub fn normalisation(&self) -> &Normalisation {
        &self.norm
    }

    /// Provenance.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// Provenance, to fill in after training.
    pub fn info_mut(&mut self) -> &mut ModelInfo {
        &mut self.info
    }

    /// IM(q, Δp) for one sample (allocation-free with a reused workspace).
    pub fn infer_one(&self, q: &Joints, dp: &Vector3<f64>, ws: &mut OneWorkspace) -> Joints {
        let mut x = [0.0f32; INPUT_WIDTH];
        let mut u = [0.0f32; OUTPUT_WIDTH];
        self.norm.encode_input(q, dp, &mut x);
        self.mlp.forward_one(&x, &mut u, ws);
        self.norm.decode_output(&u)
    }

    /// Whether the model was trained with the kinematics of `arm` (DH table and tool).
    ///
    /// # Errors
    /// [`LearnError::Mismatch`] naming the kinematic model or the tool.
    pub fn check_kinematics(&self, arm: &Arm) -> Result<(), LearnError> {
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        let (mine, theirs) = (&self.info.dh, arm.dh());
        let same = close(&mine.theta, &theirs.theta)
            && close(&mine.a, &theirs.a)
            && close(&mine.d, &theirs.d)
            && close(&mine.alpha, &theirs.alpha);
        if !same {
            return Err(LearnError::Mismatch {
                path: PathBuf::new(),
                field: "kinematic model (DH table)",
                found: to_json(mine),
                expected: to_json(theirs),
            });
        }
        let t = arm.tool().tip_offset();
        let tip = [t.x, t.y, t.z];
        if !close(&self.info.tool_tip_m, &tip) {
            return Err(LearnError::Mismatch {
                path: PathBuf::new(),
                field: "tool tip offset (m)",
                found: format!("{:?}", self.info.tool_tip_m),
                expected: format!("{tip:?}"),
            });
        }
        Ok(())
    }

    /// The safetensors bytes of this model.
    pub fn to_bytes(&self) -> Result<Vec<u8>, LearnError> {
        let mut buffers: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (i, layer) in self.mlp.layers().iter().enumerate() {
            buffers.push((
                format!("layers.{i}.weight"),
                vec![layer.n_out, layer.n_in],
                le_bytes(&layer.w),
            ));
            buffers.push((
                format!("layers.{i}.bias"),
                vec![layer.n_out],
                le_bytes(&layer.b),
            ));
        }
        let mut views = Vec::with_capacity(buffers.len());
        for (name, shape, data) in &buffers {
            let view = TensorView::new(Dtype::F32, shape.clone(), data)
                .map_err(|e| LearnError::Serialise(e.to_string()))?;
            views.push((name.clone(), view));
        }
        let n = &self.norm;
        let i = &self.info;
        let mut meta = HashMap::new();
        let mut put = |k: &str, v: String| {
            meta.insert(k.to_string(), v);
        };
        put("format", FORMAT.into());
        put("format_version", FORMAT_VERSION.into());
        put("architecture", join(self.mlp.sizes()));
        put("hidden_activation", "relu".into());
        put("output_activation", "sigmoid".into());
        put("output_scale_rad", n.dq_max_rad.to_string());
        put("input_q_lower_rad", to_json(&n.q_lower));
        put("input_q_upper_rad", to_json(&n.q_upper));
        put("input_dp_scale_m", n.dp_scale_m.to_string());
        put("dh", to_json(&i.dh));
        put("tool_tip_m", to_json(&i.tool_tip_m));
        put("resolution_deg", i.resolution_deg.to_string());
        put("seed", i.seed.to_string());
        put("method", i.method.clone());
        put("git_revision", i.git_revision.clone());
        put("settings", i.settings_json.clone());
        put("train_s", i.train_s.to_string());
        if let Some(p) = i.heldout_mean_mm {
            put("heldout_mean_mm", p.to_string());
        }
        safetensors::serialize(views, &Some(meta)).map_err(|e| LearnError::Serialise(e.to_string()))
    }

    /// Writes the model atomically: a temporary file in the same directory, fsync, rename,
    /// fsync of the directory. An interrupted save never leaves a partial file under `path`.
    pub fn save(&self, path: &Path) -> Result<(), LearnError> {
        let bytes = self.to_bytes()?;
        write_atomically(path, &bytes)
    }

    /// Reads a model file and checks it against this code's architecture and normalisation.
    ///
    /// # Errors
    /// [`LearnError::Io`] when unreadable, [`LearnError::Corrupt`] when truncated or not a
    /// model, [`LearnError::Mismatch`] naming the first field that differs from the code.
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let bytes = std::fs::read(path).map_err(|source| LearnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }

    /// [`InverseModel::load`] from bytes; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, LearnError> {
        let corrupt = |reason: String| LearnError::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let mismatch =
            |field: &'static str, found: String, expected: String| LearnError::Mismatch {
                path: path.to_path_buf(),
                field,
                found,
                expected,
            };
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| corrupt(e.to_string()))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let get = |k: &'static str| -> Result<&String, LearnError> {
            meta.get(k)
                .ok_or_else(|| corrupt(format!("metadata key {k:?} missing")))
        };
        if get("format")? != FORMAT {
            return Err(mismatch("format", get("format")?.clone(), FORMAT.into()));
        }
        if get("format_version")? != FORMAT_VERSION {
            return Err(mismatch(
                "format_version",
                get("format_version")?.clone(),
                FORMAT_VERSION.into(),
            ));
        }
        let arch = get("architecture")?;
        if *arch != join(&ARCHITECTURE) {
            return Err(mismatch("architecture", arch.clone(), join(&ARCHITECTURE)));
        }
        for (key, expected) in [
            ("hidden_activation", "relu"),
            ("output_activation", "sigmoid"),
        ] {
            let found = get(key)?;
            if found != expected {
                let field = if key == "hidden_activation" {
                    "hidden activation"
                } else {
                    "output activation"
                };
                return Err(mismatch(field, found.clone(), expected.into()));
            }
        }
        let norm = Normalisation::default();
        let number = |k: &'static str| -> Result<f64, LearnError> {
            get(k)?
                .parse::<f64>()
                .map_err(|e| corrupt(format!("metadata {k:?}: {e}")))
        };
        let joints = |k: &'static str| -> Result<Joints, LearnError> {
            serde_json::from_str(get(k)?).map_err(|e| corrupt(format!("metadata {k:?}: {e}")))
        };
        let near = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        let scale = number("output_scale_rad")?;
        if !near(scale, norm.dq_max_rad) {
            return Err(mismatch(
                "output scale (rad)",
                scale.to_string(),
                norm.dq_max_rad.to_string(),
            ));
        }
        let dp = number("input_dp_scale_m")?;
        if !near(dp, norm.dp_scale_m) {
            return Err(mismatch(
                "relative-position scale (m)",
                dp.to_string(),
                norm.dp_scale_m.to_string(),
            ));
        }
        for (key, expected) in [
            ("input_q_lower_rad", norm.q_lower),
            ("input_q_upper_rad", norm.q_upper),
        ] {
            let found = joints(key)?;
            if !found.iter().zip(&expected).all(|(a, b)| near(*a, *b)) {
                return Err(mismatch(
                    "joint normalisation range",
                    to_json(&found),
                    to_json(&expected),
                ));
            }
        }
        let info = ModelInfo {
            method: get("method")?.clone(),
            dh: serde_json::from_str(get("dh")?)
                .map_err(|e| corrupt(format!("metadata \"dh\": {e}")))?,
            tool_tip_m: serde_json::from_str(get("tool_tip_m")?)
                .map_err(|e| corrupt(format!("metadata \"tool_tip_m\": {e}")))?,
            resolution_deg: number("resolution_deg")?,
            seed: get("seed")?
                .parse()
                .map_err(|e| corrupt(format!("metadata \"seed\": {e}")))?,
            git_revision: get("git_revision")?.clone(),
            settings_json: get("settings")?.clone(),
            train_s: number("train_s")?,
            heldout_mean_mm: match meta.get("heldout_mean_mm") {
                Some(_) => Some(number("heldout_mean_mm")?),
                None => None,
            },
        };
        let tensors = SafeTensors::deserialize(bytes).map_err(|e| corrupt(e.to_string()))?;
        let mut layers = Vec::new();
        for l in 0..ARCHITECTURE.len() - 1 {
            let (n_in, n_out) = (ARCHITECTURE[l], ARCHITECTURE[l + 1]);
            let read = |name: String, shape: Vec<usize>| -> Result<Vec<f32>, LearnError> {
                let view = tensors
                    .tensor(&name)
                    .map_err(|e| corrupt(format!("tensor {name}: {e}")))?;
                if view.dtype() != Dtype::F32 {
                    return Err(mismatch(
                        "tensor dtype",
                        format!("{name}: {:?}", view.dtype()),
                        "F32".into(),
                    ));
                }
                if view.shape() != shape.as_slice() {
                    return Err(mismatch(
                        "tensor shape",
                        format!("{name}: {:?}", view.shape()),
                        format!("{shape:?}"),
                    ));
                }
                let values: Vec<f32> = view
                    .data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect();
                if values.len() != shape.iter().product::<usize>() {
                    return Err(corrupt(format!("tensor {name}: wrong byte count")));
                }
                if let Some(bad) = values.iter().position(|v| !v.is_finite()) {
                    return Err(corrupt(format!("tensor {name}: value {bad} is not finite")));
                }
                Ok(values)
            };
            layers.push(Layer {
                n_in,
                n_out,
                w: read(format!("layers.{l}.weight"), vec![n_out, n_in])?,
                b: read(format!("layers.{l}.bias"), vec![n_out])?,
            });
        }
        Ok(InverseModel {
            mlp: Mlp::from_layers(layers),
            norm,
            info,
        })
    }
}

fn join(sizes: &[usize]) -> String {
    sizes
        .iter()
        .map(|s| s.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

fn to_json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

fn le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Writes `bytes` to `path` so that `path` holds either the old content or all of the new.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    let io = |source: std::io::Error| LearnError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| LearnError::Invalid {
            what: "model path",
            value: path.display().to_string(),
            rule: "must name a file",
        })?
        .to_string_lossy()
        .into_owned();
    let nonce: u64 = rand::random();
    let tmp = dir.join(format!(".{name}.tmp-{}-{nonce:016x}", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        File::open(&dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn model() -> InverseModel {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mlp = Mlp::random(&ARCHITECTURE, &mut rng);
        InverseModel::new(mlp, ModelInfo::new("EMSSL", &Arm::default(), 0.01, 3)).unwrap()
    }

    #[test]
    fn save_load_round_trip_keeps_weights_and_provenance() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let mut m = model();
        m.info_mut().heldout_mean_mm = Some(1.5);
        m.save(&path).unwrap();
        let back = InverseModel::load(&path).unwrap();
        assert_eq!(back.mlp(), m.mlp());
        assert_eq!(back.info(), m.info());
        back.check_kinematics(&Arm::default()).unwrap();
        // No temporary file left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn truncated_or_corrupt_files_are_errors() {
        let bytes = model().to_bytes().unwrap();
        let p = Path::new("m.safetensors");
        for cut in [0, 1, 7, 8, 100, bytes.len() / 2, bytes.len() - 1] {
            let err = InverseModel::from_bytes(&bytes[..cut], p).unwrap_err();
            assert!(
                matches!(err, LearnError::Corrupt { .. }),
                "cut {cut}: {err}"
            );
        }
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let mut b = bytes[..4096.min(bytes.len())].to_vec();
            let i = rand::Rng::gen_range(&mut rng, 0..b.len());
            b[i] ^= 0x5a;
            assert!(InverseModel::from_bytes(&b, p).is_err());
        }
        let garbage: Vec<u8> = (0..5000).map(|i| (i * 31 % 251) as u8).collect();
        assert!(InverseModel::from_bytes(&garbage, p).is_err());
    }

    #[test]
    fn mismatched_files_name_the_mismatch() {
        let m = model();
        let bytes = m.to_bytes().unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let meta = header.metadata().clone().unwrap();
        let rewrite = |key: &str, value: &str| {
            let mut meta = meta.clone();
            meta.insert(key.to_string(), value.to_string());
            let tensors = SafeTensors::deserialize(&bytes).unwrap();
            let views: Vec<_> = tensors.tensors();
            safetensors::serialize(views, &Some(meta)).unwrap()
        };
        let p = Path::new("m.safetensors");
        for (key, value, field) in [
            ("architecture", "9,512,6", "architecture"),
            ("output_activation", "tanh", "output activation"),
            ("input_dp_scale_m", "0.2", "relative-position scale (m)"),
            ("format", "something-else", "format"),
        ] {
            let err = InverseModel::from_bytes(&rewrite(key, value), p).unwrap_err();
            match &err {
                LearnError::Mismatch { field: f, .. } => assert_eq!(*f, field),
                other => panic!("{key}: {other}"),
            }
            assert!(err.to_string().contains(value), "{err}");
        }
        let other_arm = Arm::new(DhParams::ur3e(), hp_arm::Tool::default());
        let err = m.check_kinematics(&other_arm).unwrap_err();
        assert!(err.to_string().contains("DH"), "{err}");
        let no_tool = Arm::default().with_tool(hp_arm::Tool::flange());
        let err = m.check_kinematics(&no_tool).unwrap_err();
        assert!(err.to_string().contains("tool"), "{err}");
    }
}
