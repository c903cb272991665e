//! Safetensors checkpoints of parameter stores and optimiser state, written atomically and read
//! defensively (any byte string gives a value or an [`Error`], never a panic). Names and layouts
//! are those of a PyTorch `state_dict` (`trunk.0.weight` is `[out, in]`).

use crate::error::{Error, Result};
use crate::float::Float;
use crate::nn::optim::{Adam, Sgd};
use crate::nn::params::ParamStore;
use crate::shape::MAX_RANK;
use crate::tensor::Tensor;
use safetensors::tensor::{Metadata, TensorView};
use safetensors::{Dtype, SafeTensors};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The metadata key [`save_adam`] and [`save_sgd`] set to the optimiser's kind.
pub const OPTIMIZER_KEY: &str = "optimizer";
/// The metadata key [`save_adam`] and [`save_sgd`] set to the optimiser's config as JSON.
pub const OPTIMIZER_CONFIG_KEY: &str = "optimizer_config";
/// The reserved header key of safetensors' free-form metadata.
const METADATA_KEY: &str = "__metadata__";
/// The dtypes [`load_safetensors`] converts from.
const LOADABLE: &str = "F32, F64, F16 or BF16";
/// Bytes of the little-endian header-length prefix.
const LEN_BYTES: usize = 8;

static TMP_SEQ: AtomicU64 = AtomicU64::new(0);

/// Named tensors in order, as [`load_safetensors`] returns them and [`Adam::state`] gives them.
pub type NamedTensors<T> = Vec<(String, Tensor<T>)>;

/// One entry of a safetensors header, as listed by [`inspect`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorInfo {
    /// The tensor's name, e.g. `trunk.0.weight`.
    pub name: String,
    /// The safetensors dtype name, e.g. `F32`.
    pub dtype: String,
    /// The dimensions.
    pub shape: Vec<usize>,
}

/// Writes `tensors` (in `T`'s dtype, `F32` or `F64`) and `metadata` (the header's
/// `__metadata__`, omitted when empty) to `path` atomically: the bytes go to a temporary file in
/// the same directory (`<name>.tmp-<pid>-<n>`), are synced, and the file is renamed over `path`.
///
/// Fails with [`Error::TensorName`] for a duplicate name or the reserved `__metadata__`, and with
/// [`Error::Io`] if writing fails (no partial file is left at `path`).
pub fn save_safetensors<T: Float>(
    path: impl AsRef<Path>,
    tensors: &[(&str, &Tensor<T>)],
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let path = path.as_ref();
    let mut seen = HashSet::with_capacity(tensors.len());
    for (name, _) in tensors {
        let reason = if *name == METADATA_KEY {
            "the name is reserved for the header's metadata"
        } else if !seen.insert(*name) {
            "the name occurs twice"
        } else {
            continue;
        };
        return Err(Error::TensorName {
            path: path.to_path_buf(),
            name: name.to_string(),
            reason: reason.to_string(),
        });
    }
    let dtype = match T::BYTES {
        4 => Dtype::F32,
        _ => Dtype::F64,
    };
    let buffers: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, t)| {
            let mut b = Vec::with_capacity(t.numel() * T::BYTES);
            t.data().iter().for_each(|v| v.write_le(&mut b));
            b
        })
        .collect();
    let mut views = Vec::with_capacity(tensors.len());
    for ((name, t), bytes) in tensors.iter().zip(&buffers) {
        let view = TensorView::new(dtype, t.dims().to_vec(), bytes)
            .map_err(|e| io_error(path, io::Error::other(e.to_string())))?;
        views.push((*name, view));
    }
    let info = (!metadata.is_empty()).then(|| {
        metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect::<HashMap<_, _>>()
    });
    let mut bytes = safetensors::serialize(views, info)
        .map_err(|e| io_error(path, io::Error::other(e.to_string())))?;
    sort_header_metadata(&mut bytes, metadata);
    write_atomic(path, &bytes)
}

/// The `safetensors` crate writes `__metadata__` from a `HashMap`, so its entries come out in a
/// per-process random order; this rewrites them in key order, making the file's bytes a function
/// of its contents. The entries are the same, so the header keeps its length and every offset.
fn sort_header_metadata(bytes: &mut [u8], metadata: &BTreeMap<String, String>) {
    const PREFIX: &[u8] = b"{\"__metadata__\":";
    if metadata.len() < 2 || bytes.len() < 8 {
        return;
    }
    let Ok(sorted) = serde_json::to_vec(metadata) else {
        return;
    };
    let start = 8 + PREFIX.len();
    let end = start + sorted.len();
    if bytes.len() < end || &bytes[8..start] != PREFIX {
        return;
    }
    // Only replace what parses back to exactly the same entries.
    match serde_json::from_slice::<BTreeMap<String, String>>(&bytes[start..end]) {
        Ok(written) if written == *metadata => bytes[start..end].copy_from_slice(&sorted),
        _ => {}
    }
}

/// Reads every tensor of a safetensors file, converted to `T`, in file order, with the header's
/// metadata (empty when absent).
///
/// Fails with [`Error::Io`] if the file cannot be read, [`Error::Corrupt`] if it is not a valid
/// safetensors file (or holds a tensor of rank above 4), and [`Error::TensorDtype`] for a dtype
/// other than F32, F64, F16 or BF16.
pub fn load_safetensors<T: Float>(
    path: impl AsRef<Path>,
) -> Result<(NamedTensors<T>, BTreeMap<String, String>)> {
    let file = SafetensorsFile::open(path.as_ref())?;
    let tensors = file
        .metadata
        .offset_keys()
        .into_iter()
        .map(|name| {
            let t = file.tensor(&name)?;
            Ok((name, t))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((tensors, file.user_metadata()))
}

/// The name, dtype and shape of every tensor in a safetensors file, in file order; fails as
/// [`load_safetensors`] does for unreadable or invalid files.
pub fn inspect(path: impl AsRef<Path>) -> Result<Vec<TensorInfo>> {
    let file = SafetensorsFile::open(path.as_ref())?;
    Ok(file
        .metadata
        .offset_keys()
        .into_iter()
        .filter_map(|name| {
            let info = file.metadata.info(&name)?;
            Some(TensorInfo {
                dtype: info.dtype.to_string(),
                shape: info.shape.clone(),
                name,
            })
        })
        .collect())
}

/// Writes every parameter value of `store` under its name (e.g. `trunk.0.weight`, `[out, in]`).
pub fn save_params<T: Float>(
    store: &ParamStore<T>,
    path: impl AsRef<Path>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let tensors: Vec<(&str, &Tensor<T>)> = store.iter().map(|p| (p.name(), &p.value)).collect();
    save_safetensors(path, &tensors, metadata)
}

/// Overwrites every parameter value of `store` with the file's tensor of the same name (converted
/// to `T`); extra tensors in the file are ignored, gradients are left alone.
///
/// Fails, leaving `store` unchanged, with [`Error::MissingTensor`], [`Error::TensorShape`] or
/// [`Error::TensorDtype`] for a parameter the file lacks or holds in another shape or an
/// unsupported dtype, and as [`load_safetensors`] for unreadable or invalid files.
pub fn load_params_into<T: Float>(store: &mut ParamStore<T>, path: impl AsRef<Path>) -> Result<()> {
    load_params_into_prefixed(store, path, "")
}

/// [`load_params_into`] where parameter `name` is stored as `<prefix><name>` (e.g. `actor.` in a
/// file holding several networks).
pub fn load_params_into_prefixed<T: Float>(
    store: &mut ParamStore<T>,
    path: impl AsRef<Path>,
    prefix: &str,
) -> Result<()> {
    let file = SafetensorsFile::open(path.as_ref())?;
    let expected: Vec<(String, Vec<usize>)> = store
        .iter()
        .map(|p| (format!("{prefix}{}", p.name()), p.value.dims().to_vec()))
        .collect();
    let loaded = file.tensors_like(&expected)?;
    for (p, t) in store.iter_mut().zip(loaded) {
        p.value.data_mut().copy_from_slice(t.data());
    }
    Ok(())
}

/// Writes the state of `adam` ([`Adam::state`]: `step`, `exp_avg.<param>`, `exp_avg_sq.<param>`),
/// with `metadata` plus [`OPTIMIZER_KEY`] = `adam` and [`OPTIMIZER_CONFIG_KEY`] = its config as
/// JSON (these two override keys of the same name in `metadata`).
pub fn save_adam<T: Float>(
    adam: &Adam<T>,
    path: impl AsRef<Path>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let config = serde_json::to_string(adam.config()).expect("AdamConfig serialises");
    save_state(&adam.state(), "adam", config, path.as_ref(), metadata)
}

/// Restores the state of `adam` from a file written by [`save_adam`] (the config is not
/// restored: `adam` keeps its own). Fails, changing nothing, as [`load_params_into`] does for
/// missing or misshapen entries, and with [`Error::OptimState`] if the file holds another
/// optimiser's state.
pub fn load_adam_into<T: Float>(adam: &mut Adam<T>, path: impl AsRef<Path>) -> Result<()> {
    let state = load_state_like(&adam.state(), "adam", path.as_ref())?;
    adam.load_state(&state)
}

/// Writes the state of `sgd` ([`Sgd::state`]) as [`save_adam`] does, with optimiser kind `sgd`.
pub fn save_sgd<T: Float>(
    sgd: &Sgd<T>,
    path: impl AsRef<Path>,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let config = serde_json::to_string(sgd.config()).expect("SgdConfig serialises");
    save_state(&sgd.state(), "sgd", config, path.as_ref(), metadata)
}

/// Restores the state of `sgd` from a file written by [`save_sgd`], as [`load_adam_into`] does.
pub fn load_sgd_into<T: Float>(sgd: &mut Sgd<T>, path: impl AsRef<Path>) -> Result<()> {
    let state = load_state_like(&sgd.state(), "sgd", path.as_ref())?;
    sgd.load_state(&state)
}

fn save_state<T: Float>(
    state: &[(String, Tensor<T>)],
    kind: &str,
    config: String,
    path: &Path,
    metadata: &BTreeMap<String, String>,
) -> Result<()> {
    let mut metadata = metadata.clone();
    metadata.insert(OPTIMIZER_KEY.to_string(), kind.to_string());
    metadata.insert(OPTIMIZER_CONFIG_KEY.to_string(), config);
    let tensors: Vec<(&str, &Tensor<T>)> = state.iter().map(|(n, t)| (n.as_str(), t)).collect();
    save_safetensors(path, &tensors, &metadata)
}

fn load_state_like<T: Float>(
    like: &[(String, Tensor<T>)],
    kind: &str,
    path: &Path,
) -> Result<Vec<(String, Tensor<T>)>> {
    let file = SafetensorsFile::open(path)?;
    if let Some(found) = file.user_metadata().get(OPTIMIZER_KEY)
        && found != kind
    {
        return Err(Error::OptimState(format!(
            "{}: holds {found} state, expected {kind}",
            path.display()
        )));
    }
    let expected: Vec<(String, Vec<usize>)> = like
        .iter()
        .map(|(n, t)| (n.clone(), t.dims().to_vec()))
        .collect();
    let tensors = file.tensors_like(&expected)?;
    Ok(like.iter().map(|(n, _)| n.clone()).zip(tensors).collect())
}

fn io_error(path: &Path, source: io::Error) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to a synced sibling temporary file, renames it over `path`, then syncs the
/// directory (best effort).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let Some(file_name) = path.file_name() else {
        let e = io::Error::new(io::ErrorKind::InvalidInput, "the path has no file name");
        return Err(io_error(path, e));
    };
    let mut tmp_name = file_name.to_os_string();
    let seq = TMP_SEQ.fetch_add(1, Ordering::Relaxed);
    tmp_name.push(format!(".tmp-{}-{seq}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(tmp_name);
    let written = (|| -> io::Result<()> {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_error(&tmp, e));
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(io_error(path, e));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// A whole safetensors file in memory with its validated header.
struct SafetensorsFile<'p> {
    path: &'p Path,
    bytes: Vec<u8>,
    /// Offset of the data section (8 + header length).
    data_start: usize,
    metadata: Metadata,
}

impl<'p> SafetensorsFile<'p> {
    fn open(path: &'p Path) -> Result<Self> {
        let bytes = crate::io::read_regular_file(path, crate::io::MAX_TENSOR_FILE_BYTES)
            .map_err(|e| io_error(path, e))?;
        let corrupt = |reason: String| Error::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let Some(prefix) = bytes.get(..LEN_BYTES) else {
            return Err(corrupt(format!(
                "{} bytes, shorter than the 8-byte header length",
                bytes.len()
            )));
        };
        let n = u64::from_le_bytes(prefix.try_into().expect("8 bytes"));
        let available = (bytes.len() - LEN_BYTES) as u64;
        if n > available {
            return Err(corrupt(format!(
                "header length {n} exceeds the {available} bytes after it"
            )));
        }
        let n = n as usize;
        let data_len = (available as usize - n) as u64;
        guard_offsets(&bytes[LEN_BYTES..LEN_BYTES + n], data_len).map_err(&corrupt)?;
        let (header_len, metadata) =
            SafeTensors::read_metadata(&bytes).map_err(|e| corrupt(e.to_string()))?;
        if header_len != n {
            return Err(corrupt(format!("header length {header_len}, expected {n}")));
        }
        Ok(SafetensorsFile {
            path,
            data_start: LEN_BYTES + n,
            bytes,
            metadata,
        })
    }

    fn user_metadata(&self) -> BTreeMap<String, String> {
        self.metadata
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default()
    }

    /// The tensor `name` converted to `T`.
    fn tensor<T: Float>(&self, name: &str) -> Result<Tensor<T>> {
        let info = self
            .metadata
            .info(name)
            .ok_or_else(|| Error::MissingTensor {
                path: self.path.to_path_buf(),
                name: name.to_string(),
            })?;
        let corrupt = |reason: String| Error::Corrupt {
            path: self.path.to_path_buf(),
            reason,
        };
        let (s, e) = info.data_offsets;
        let data = self
            .bytes
            .get(self.data_start..)
            .and_then(|d| d.get(s..e))
            .ok_or_else(|| {
                corrupt(format!(
                    "tensor `{name}` has offsets [{s}, {e}) outside the data"
                ))
            })?;
        if info.shape.len() > MAX_RANK {
            return Err(corrupt(format!(
                "tensor `{name}` has shape {:?}, of rank above {MAX_RANK}",
                info.shape
            )));
        }
        let values = decode::<T>(info.dtype, data).ok_or_else(|| Error::TensorDtype {
            path: self.path.to_path_buf(),
            name: name.to_string(),
            found: info.dtype.to_string(),
            expected: LOADABLE.to_string(),
        })?;
        Tensor::from_vec(values, &info.shape).map_err(|e| corrupt(format!("tensor `{name}`: {e}")))
    }

    /// The tensors named in `expected`, each checked against its dims, in that order.
    fn tensors_like<T: Float>(&self, expected: &[(String, Vec<usize>)]) -> Result<Vec<Tensor<T>>> {
        let mut out = Vec::with_capacity(expected.len());
        for (name, dims) in expected {
            let info = self
                .metadata
                .info(name)
                .ok_or_else(|| Error::MissingTensor {
                    path: self.path.to_path_buf(),
                    name: name.clone(),
                })?;
            if &info.shape != dims {
                return Err(Error::TensorShape {
                    path: self.path.to_path_buf(),
                    name: name.clone(),
                    found: info.shape.clone(),
                    expected: dims.clone(),
                });
            }
            out.push(self.tensor(name)?);
        }
        Ok(out)
    }
}

/// Checks every tensor's `data_offsets` in a header against the data length before the
/// safetensors crate sees it: its validation adds the last offset to the header length unchecked,
/// which overflows for offsets near `u64::MAX`. Headers that are not a JSON object of objects are
/// left for the crate to reject.
fn guard_offsets(header: &[u8], data_len: u64) -> std::result::Result<(), String> {
    let Ok(serde_json::Value::Object(map)) = serde_json::from_slice::<serde_json::Value>(header)
    else {
        return Ok(());
    };
    for (name, entry) in &map {
        if name == METADATA_KEY {
            continue;
        }
        let Some(offsets) = entry.get("data_offsets").and_then(|o| o.as_array()) else {
            continue;
        };
        for o in offsets {
            if o.as_u64().is_some_and(|o| o > data_len) {
                return Err(format!(
                    "tensor `{name}` has offset {o} beyond the {data_len} data bytes"
                ));
            }
        }
    }
    Ok(())
}

/// Little-endian values of a loadable dtype converted to `T`; `None` for other dtypes.
fn decode<T: Float>(dtype: Dtype, data: &[u8]) -> Option<Vec<T>> {
    fn each<T: Float, const N: usize>(data: &[u8], f: impl Fn([u8; N]) -> f64) -> Vec<T> {
        data.chunks_exact(N)
            .map(|c| T::from_f64(f(c.try_into().expect("chunk of N bytes"))))
            .collect()
    }
    Some(match dtype {
        Dtype::F32 => each::<T, 4>(data, |b| f32::from_le_bytes(b) as f64),
        Dtype::F64 => each::<T, 8>(data, f64::from_le_bytes),
        Dtype::F16 => each::<T, 2>(data, |b| f16_to_f32(u16::from_le_bytes(b)) as f64),
        Dtype::BF16 => each::<T, 2>(data, |b| bf16_to_f32(u16::from_le_bytes(b)) as f64),
        _ => return None,
    })
}

/// IEEE binary16 to f32 (exact).
fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let mant = (h & 0x3ff) as u32;
    let bits = match exp {
        0 if mant == 0 => sign,
        0 => {
            // Subnormal: mant · 2⁻²⁴, exact in f32.
            let v = mant as f32 * f32::from_bits(0x3380_0000);
            return if sign != 0 { -v } else { v };
        }
        0x1f => sign | 0x7f80_0000 | (mant << 13),
        _ => sign | ((exp + 112) << 23) | (mant << 13),
    };
    f32::from_bits(bits)
}

/// bfloat16 to f32 (exact: the high half of an f32).
fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_conversions() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3800), 0.5);
        assert_eq!(f16_to_f32(0x7bff), 65504.0);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24));
        assert_eq!(f16_to_f32(0x83ff), -(1023.0 * 2f32.powi(-24)));
        assert_eq!(f16_to_f32(0x0400), 2f32.powi(-14));
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert_eq!(f16_to_f32(0xfc00), f32::NEG_INFINITY);
        assert!(f16_to_f32(0x7e00).is_nan());
        assert!(f16_to_f32(0x8000).is_sign_negative() && f16_to_f32(0x8000) == 0.0);
        assert_eq!(bf16_to_f32(0x3f80), 1.0);
        assert_eq!(bf16_to_f32(0xc020), -2.5);
    }

    #[test]
    fn files_with_the_same_contents_have_the_same_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let t = Tensor::<f32>::from_vec(vec![1.0, 2.0, 3.0], &[3]).unwrap();
        let metadata: BTreeMap<String, String> = (0..12)
            .map(|i| (format!("key{i:02}"), format!("value \"{i}\"")))
            .collect();
        let files: Vec<Vec<u8>> = (0..4)
            .map(|k| {
                let path = dir.path().join(format!("f{k}.safetensors"));
                save_safetensors(&path, &[("w", &t)], &metadata).unwrap();
                std::fs::read(&path).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| *f == files[0]));
        // The metadata entries are in key order, and the file still loads as written.
        let header = String::from_utf8_lossy(&files[0]).into_owned();
        let positions: Vec<usize> = metadata
            .keys()
            .map(|k| header.find(&format!("\"{k}\"")).unwrap())
            .collect();
        assert!(positions.windows(2).all(|w| w[0] < w[1]), "{header}");
        let (tensors, back) = load_safetensors::<f32>(dir.path().join("f0.safetensors")).unwrap();
        assert_eq!(back, metadata);
        assert_eq!(tensors[0].1.data(), t.data());
    }

    #[test]
    fn guard_rejects_huge_offsets() {
        let h = br#"{"a":{"dtype":"U8","shape":[18446744073709551000],"data_offsets":[0,18446744073709551000]}}"#;
        assert!(guard_offsets(h, 10).is_err());
        assert!(guard_offsets(br#"{"a":{"data_offsets":[0,10]}}"#, 10).is_ok());
        assert!(guard_offsets(b"not json", 10).is_ok());
    }
}
