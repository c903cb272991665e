//! Loading a Hugging Face Decision Transformer checkpoint unchanged: `config.json` plus
//! `model.safetensors` as `save_pretrained` writes them. Pickle checkpoints
//! (`pytorch_model.bin`) are refused with the one-line conversion in the error.

use std::io::Read;
use std::path::Path;

use autodiff::Float;

use super::config::DtConfig;
use super::model::DecisionTransformer;
use crate::error::{Result, RlError};

/// The weights file `save_pretrained(safe_serialization=True)` writes.
pub const SAFETENSORS_FILE: &str = "model.safetensors";
/// The pickle weights file older `save_pretrained` wrote.
pub const PICKLE_FILE: &str = "pytorch_model.bin";

impl<T: Float> DecisionTransformer<T> {
    /// The model in a directory holding `config.json` and `model.safetensors` (a hub download).
    ///
    /// Fails with [`RlError::PickleCheckpoint`] when the directory has only
    /// `pytorch_model.bin`, and as [`DecisionTransformer::load`] otherwise.
    pub fn from_pretrained(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref();
        let weights = dir.join(SAFETENSORS_FILE);
        if !weights.exists() && dir.join(PICKLE_FILE).exists() {
            return Err(RlError::PickleCheckpoint {
                path: dir.join(PICKLE_FILE),
            });
        }
        Self::load(dir.join("config.json"), weights)
    }

    /// The model of the `config.json` at `config` with the weights of the safetensors file at
    /// `weights`, every tensor under its HF name (extra tensors such as `encoder.wte.weight` or
    /// old causal-mask buffers are ignored; F32, F64, F16 and BF16 are converted to `T`).
    ///
    /// Fails with [`RlError::ModelConfig`] for a bad key of `config.json`,
    /// [`RlError::PickleCheckpoint`] for a pickle or zip file, and [`RlError::Checkpoint`] for a
    /// missing or mis-shaped tensor (named in the error: a file without `encoder.wpe.weight` is
    /// refused, where HF would initialise it at random) or an unreadable file.
    pub fn load(config: impl AsRef<Path>, weights: impl AsRef<Path>) -> Result<Self> {
        let config = DtConfig::from_file(config.as_ref())?;
        let weights = weights.as_ref();
        if is_pickle(weights) {
            return Err(RlError::PickleCheckpoint {
                path: weights.to_path_buf(),
            });
        }
        let mut model = DecisionTransformer {
            params: layout_store(&config),
            config,
        };
        autodiff::load_params_into(&mut model.params, weights)
            .map_err(|e| RlError::checkpoint(weights, e))?;
        Ok(model)
    }
}

impl DecisionTransformer<f32> {
    /// Writes the model into `dir` (created if needed) as `save_pretrained` lays a hub checkpoint
    /// out: `config.json` ([`DtConfig::to_hf_json`] with the dropout rates `pdrop` =
    /// `[embd, attn, resid]`) and `model.safetensors` (F32, metadata `format` = `pt`, every
    /// parameter under its HF name plus the unused `encoder.wte.weight` as zeros, so
    /// `transformers` reports no missing key), each written atomically.
    pub fn save_pretrained(&self, dir: impl AsRef<Path>, pdrop: [f64; 3]) -> Result<()> {
        let dir = dir.as_ref();
        let io = |path: &Path, source| RlError::Io {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let wte = autodiff::Tensor::<f32>::zeros(&[1, self.config.hidden_size]);
        let mut tensors: Vec<(&str, &autodiff::Tensor<f32>)> =
            self.params.iter().map(|p| (p.name(), &p.value)).collect();
        tensors.push(("encoder.wte.weight", &wte));
        let weights = dir.join(SAFETENSORS_FILE);
        let meta = [("format".to_string(), "pt".to_string())].into();
        autodiff::save_safetensors(&weights, &tensors, &meta)
            .map_err(|e| RlError::checkpoint(&weights, e))?;
        let json = serde_json::to_string_pretty(&self.config.to_hf_json(pdrop))
            .expect("a JSON value serialises")
            + "\n";
        let (path, tmp) = (dir.join("config.json"), dir.join(".config.json.tmp"));
        std::fs::write(&tmp, json).map_err(|e| io(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io(&path, e))
    }
}

/// A store of zeros in the model's layout.
fn layout_store<T: Float>(config: &DtConfig) -> autodiff::ParamStore<T> {
    let mut store = autodiff::ParamStore::new();
    for (name, dims) in DecisionTransformer::<T>::param_layout(config) {
        store.push(name, autodiff::Tensor::zeros(&dims));
    }
    store
}

/// True for a PyTorch checkpoint: a `.bin`/`.pt`/`.pth`/`.ckpt` name, or a file that is not
/// laid out as safetensors (8 length bytes, then `{`) and starts like a zip archive
/// (`torch.save`'s format since 1.6) or a pickle stream (protocol 2 to 5).
fn is_pickle(path: &Path) -> bool {
    let by_name = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e, "bin" | "pt" | "pth" | "ckpt"));
    let mut head = [0u8; 9];
    let by_bytes = std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| {
            head[8] != b'{'
                && (head.starts_with(b"PK\x03\x04")
                    || (head[0] == 0x80 && (2..=5).contains(&head[1])))
        });
    by_name || by_bytes
}
