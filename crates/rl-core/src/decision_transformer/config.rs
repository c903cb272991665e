//! [`DtConfig`]: a Hugging Face `DecisionTransformerConfig` read from its `config.json`.
//!
//! Keys absent from the file take `DecisionTransformerConfig`'s class defaults, as
//! `from_pretrained` does; a key of the wrong type or out of range is an
//! [`RlError::ModelConfig`] naming it. Keys the forward pass does not use (dropout rates,
//! `initializer_range`, token ids, `use_cache`, …) are ignored.

use std::path::Path;

use serde_json::{Map, Value};

use crate::error::{Result, RlError};

/// The context length K when `config.json` has no `max_length` key: `PretrainedConfig`'s
/// generic default, which is what the hub checkpoints' evaluation code reads
/// (docs/baselines.md §5.1).
pub const DEFAULT_CONTEXT_LEN: usize = 20;

/// The epsilon of `embed_ln`, a plain `nn.LayerNorm(hidden_size)` (not `layer_norm_epsilon`).
pub const EMBED_LN_EPS: f64 = 1e-5;

/// The MLP activation of the GPT-2 blocks (`activation_function`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DtActivation {
    /// `relu` (the paper's checkpoints).
    Relu,
    /// `gelu_new` or `gelu_pytorch_tanh`: GELU in the tanh approximation.
    GeluTanh,
}

/// The architecture of a Decision Transformer, as its `config.json` gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct DtConfig {
    /// State (observation) length.
    pub state_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Width of every token (`hidden_size`; `n_embd` is not used by the model).
    pub hidden_size: usize,
    /// Number of GPT-2 blocks.
    pub n_layer: usize,
    /// Attention heads per block (they split `hidden_size`).
    pub n_head: usize,
    /// Width of the blocks' MLP (`n_inner`, or 4·`hidden_size` when null).
    pub n_inner: usize,
    /// Rows of the timestep table: timesteps must be below this.
    pub max_ep_len: usize,
    /// Rows of `encoder.wpe` (only row 0 is read, see [`super::DecisionTransformer`]).
    pub n_positions: usize,
    /// The blocks' MLP activation.
    pub activation: DtActivation,
    /// Whether the action head ends in tanh.
    pub action_tanh: bool,
    /// Epsilon of the blocks' LayerNorms and `ln_f`.
    pub layer_norm_epsilon: f64,
    /// Whether attention scores are divided by √(head width).
    pub scale_attn_weights: bool,
    /// Whether block l's scores are further divided by l + 1.
    pub scale_attn_by_inverse_layer_idx: bool,
    /// Context length K in timesteps (`max_length`, else [`DEFAULT_CONTEXT_LEN`]).
    pub context_len: usize,
}

impl DtConfig {
    /// The configuration of the paper's hub checkpoints
    /// (`edbeeching/decision-transformer-gym-{halfcheetah,walker2d}-expert`, docs/baselines.md §5.1).
    pub fn gym_expert() -> DtConfig {
        DtConfig {
            state_dim: 17,
            act_dim: 6,
            hidden_size: 128,
            n_layer: 3,
            n_head: 1,
            n_inner: 512,
            max_ep_len: 1000,
            n_positions: 1024,
            activation: DtActivation::Relu,
            action_tanh: true,
            layer_norm_epsilon: 1e-5,
            scale_attn_weights: true,
            scale_attn_by_inverse_layer_idx: false,
            context_len: DEFAULT_CONTEXT_LEN,
        }
    }

    /// Reads a `config.json` (`path` names the file in errors).
    pub fn from_file(path: &Path) -> Result<DtConfig> {
        let text = autodiff::read_text_file(path).map_err(|source| RlError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        DtConfig::from_json(&text, path)
    }

    /// Parses the text of a `config.json`; `path` names it in errors.
    pub fn from_json(text: &str, path: &Path) -> Result<DtConfig> {
        let bad = |key: &str, reason: String| RlError::ModelConfig {
            path: path.to_path_buf(),
            key: key.to_string(),
            reason,
        };
        let value: Value =
            serde_json::from_str(text).map_err(|e| bad("(file)", format!("not JSON: {e}")))?;
        let Value::Object(map) = value else {
            return Err(bad("(file)", "not a JSON object".into()));
        };
        let keys = Keys {
            map: &map,
            bad: &bad,
        };
        if let Some(t) = map.get("model_type")
            && t.as_str() != Some("decision_transformer")
        {
            return Err(bad(
                "model_type",
                format!("{t} is not \"decision_transformer\""),
            ));
        }
        let hidden_size = keys.dim("hidden_size", 128)?;
        let n_head = keys.dim("n_head", 1)?;
        if !hidden_size.is_multiple_of(n_head) {
            return Err(bad(
                "n_head",
                format!("{n_head} heads do not divide hidden_size {hidden_size}"),
            ));
        }
        let n_inner = match map.get("n_inner") {
            None | Some(Value::Null) => 4 * hidden_size,
            Some(_) => keys.dim("n_inner", 0)?,
        };
        let activation = match keys.string("activation_function", "relu")?.as_str() {
            "relu" => DtActivation::Relu,
            "gelu_new" | "gelu_pytorch_tanh" => DtActivation::GeluTanh,
            other => {
                return Err(bad(
                    "activation_function",
                    format!("\"{other}\" is not supported (relu, gelu_new, gelu_pytorch_tanh)"),
                ));
            }
        };
        if keys.flag("add_cross_attention", false)? {
            return Err(bad(
                "add_cross_attention",
                "cross-attention is not supported".into(),
            ));
        }
        let layer_norm_epsilon = keys.number("layer_norm_epsilon", 1e-5)?;
        if !(layer_norm_epsilon > 0.0 && layer_norm_epsilon.is_finite()) {
            return Err(bad(
                "layer_norm_epsilon",
                format!("{layer_norm_epsilon} is not > 0"),
            ));
        }
        Ok(DtConfig {
            state_dim: keys.dim("state_dim", 17)?,
            act_dim: keys.dim("act_dim", 4)?,
            hidden_size,
            n_layer: keys.dim("n_layer", 3)?,
            n_head,
            n_inner,
            max_ep_len: keys.dim("max_ep_len", 4096)?,
            n_positions: keys.dim("n_positions", 1024)?,
            activation,
            action_tanh: keys.flag("action_tanh", true)?,
            layer_norm_epsilon,
            scale_attn_weights: keys.flag("scale_attn_weights", true)?,
            scale_attn_by_inverse_layer_idx: keys.flag("scale_attn_by_inverse_layer_idx", false)?,
            context_len: keys.dim("max_length", DEFAULT_CONTEXT_LEN)?,
        })
    }

    /// Width of one attention head.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.n_head
    }

    /// The `config.json` of this architecture with the dropout rates `[embd, attn, resid]`,
    /// with the keys `DecisionTransformerConfig.save_pretrained` writes (GPT-2's token ids and
    /// `vocab_size` 1 included); `max_length` only when K is not the default 20.
    pub fn to_hf_json(&self, pdrop: [f64; 3]) -> Value {
        let activation = match self.activation {
            DtActivation::Relu => "relu",
            DtActivation::GeluTanh => "gelu_new",
        };
        let n_inner = if self.n_inner == 4 * self.hidden_size {
            Value::Null
        } else {
            self.n_inner.into()
        };
        let mut v = serde_json::json!({
            "act_dim": self.act_dim,
            "action_tanh": self.action_tanh,
            "activation_function": activation,
            "add_cross_attention": false,
            "architectures": ["DecisionTransformerModel"],
            "attn_pdrop": pdrop[1],
            "bos_token_id": 50256,
            "embd_pdrop": pdrop[0],
            "eos_token_id": 50256,
            "hidden_size": self.hidden_size,
            "initializer_range": 0.02,
            "layer_norm_epsilon": self.layer_norm_epsilon,
            "max_ep_len": self.max_ep_len,
            "model_type": "decision_transformer",
            "n_head": self.n_head,
            "n_inner": n_inner,
            "n_layer": self.n_layer,
            "n_positions": self.n_positions,
            "reorder_and_upcast_attn": false,
            "resid_pdrop": pdrop[2],
            "scale_attn_by_inverse_layer_idx": self.scale_attn_by_inverse_layer_idx,
            "scale_attn_weights": self.scale_attn_weights,
            "state_dim": self.state_dim,
            "use_cache": true,
            "vocab_size": 1
        });
        if self.context_len != DEFAULT_CONTEXT_LEN {
            v["max_length"] = self.context_len.into();
        }
        v
    }
}

/// Typed reads of a config's keys, each error naming its key.
struct Keys<'a, F> {
    map: &'a Map<String, Value>,
    bad: &'a F,
}

impl<F: Fn(&str, String) -> RlError> Keys<'_, F> {
    /// A dimension ≥ 1.
    fn dim(&self, key: &str, default: usize) -> Result<usize> {
        match self.map.get(key) {
            None => Ok(default),
            Some(v) => match v.as_u64() {
                Some(n) if n >= 1 => {
                    usize::try_from(n).map_err(|_| (self.bad)(key, format!("{n} is too large")))
                }
                _ => Err((self.bad)(key, format!("{v} is not an integer ≥ 1"))),
            },
        }
    }

    fn flag(&self, key: &str, default: bool) -> Result<bool> {
        match self.map.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_bool()
                .ok_or_else(|| (self.bad)(key, format!("{v} is not true or false"))),
        }
    }

    fn number(&self, key: &str, default: f64) -> Result<f64> {
        match self.map.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_f64()
                .ok_or_else(|| (self.bad)(key, format!("{v} is not a number"))),
        }
    }

    fn string(&self, key: &str, default: &str) -> Result<String> {
        match self.map.get(key) {
            None => Ok(default.to_string()),
            Some(v) => v
                .as_str()
                .map(str::to_string)
                .ok_or_else(|| (self.bad)(key, format!("{v} is not a string"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<DtConfig> {
        DtConfig::from_json(text, Path::new("config.json"))
    }

    #[test]
    fn hub_config_reads_as_the_gym_expert_preset() {
        let text = r#"{"act_dim": 6, "action_tanh": true, "activation_function": "relu",
            "hidden_size": 128, "layer_norm_epsilon": 1e-05, "max_ep_len": 1000,
            "model_type": "decision_transformer", "n_embd": 768, "n_head": 1, "n_inner": null,
            "n_layer": 3, "n_positions": 1024, "resid_pdrop": 0.1, "state_dim": 17,
            "transformers_version": "4.17.0.dev0", "vocab_size": 1}"#;
        assert_eq!(parse(text).unwrap(), DtConfig::gym_expert());
    }

    #[test]
    fn bad_keys_are_named() {
        for (text, key) in [
            (r#"{"n_head": "one"}"#, "n_head"),
            (r#"{"state_dim": 0}"#, "state_dim"),
            (r#"{"hidden_size": 128, "n_head": 3}"#, "n_head"),
            (r#"{"act_dim": -2}"#, "act_dim"),
            (r#"{"activation_function": "swish"}"#, "activation_function"),
            (r#"{"action_tanh": 1}"#, "action_tanh"),
            (r#"{"model_type": "gpt2"}"#, "model_type"),
            (r#"{"layer_norm_epsilon": 0}"#, "layer_norm_epsilon"),
            (r#"[1, 2]"#, "(file)"),
            (r#"{"n_layer": 3"#, "(file)"),
        ] {
            match parse(text) {
                Err(RlError::ModelConfig { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: expected an error naming `{key}`, got {other:?}"),
            }
        }
        let e = parse(r#"{"n_head": "one"}"#).unwrap_err().to_string();
        assert!(e.contains("`n_head`") && e.contains("config.json"), "{e}");
    }

    #[test]
    fn missing_keys_take_the_class_defaults() {
        let c = parse(r#"{"max_length": 30, "n_inner": 64}"#).unwrap();
        assert_eq!((c.act_dim, c.max_ep_len, c.n_inner), (4, 4096, 64));
        assert_eq!(c.context_len, 30);
    }
}
