//! Checkpoint tests: an independently written PyTorch-style MLP state_dict
//! (`tests/fixtures/make_torch_mlp.py`), bit-exact round trips, every bad-file error, and fuzzing.

use autodiff::nn::checkpoint::{
    TensorInfo, inspect, load_adam_into, load_params_into, load_params_into_prefixed,
    load_safetensors, load_sgd_into, save_adam, save_params, save_safetensors, save_sgd,
};
use autodiff::nn::optim::{Adam, AdamConfig, Sgd, SgdConfig};
use autodiff::{Error, Float, ParamStore, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

// === An allocation counter, for the hot-path test of the optimisers ===

/// Counts heap allocations per thread (tests run on parallel threads).
struct CountingAlloc;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_allocation() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// === Fixture helpers (reused by the `Mlp` fixture test) ===

/// Path of `torch_mlp.safetensors`: a PyTorch-named MLP 5 → 16 → 16 → 3 (ReLU, ReLU, Tanh), f32.
pub fn fixture_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/torch_mlp.safetensors")
}

/// The fixture's 4 inputs `[5]` and the outputs `[3]` the generator computed in f64.
pub fn fixture_io() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/torch_mlp_io.json");
    let text = std::fs::read_to_string(path).expect("read torch_mlp_io.json");
    let json: serde_json::Value = serde_json::from_str(&text).expect("parse torch_mlp_io.json");
    let rows = |key: &str| -> Vec<Vec<f64>> {
        json[key]
            .as_array()
            .expect("array of rows")
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect()
            })
            .collect()
    };
    (rows("inputs"), rows("outputs"))
}

// === Helpers ===

const FIXTURE_NAMES: [&str; 6] = [
    "trunk.0.weight",
    "trunk.0.bias",
    "trunk.2.weight",
    "trunk.2.bias",
    "trunk.4.weight",
    "trunk.4.bias",
];
const FIXTURE_SHAPES: [&[usize]; 6] = [&[16, 5], &[16], &[16, 16], &[16], &[3, 16], &[3]];

/// A safetensors file from a header JSON and data, padded as the spec says.
fn raw_file(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.as_bytes().to_vec();
    h.resize(h.len().next_multiple_of(8), b' ');
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&h);
    out.extend_from_slice(data);
    out
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn fixture_store<T: Float>() -> ParamStore<T> {
    let mut s = ParamStore::new();
    for (name, dims) in FIXTURE_NAMES.iter().zip(FIXTURE_SHAPES) {
        s.push(*name, Tensor::zeros(dims));
    }
    s
}

fn random_store<T: Float>(rng: &mut ChaCha8Rng) -> ParamStore<T> {
    let mut s = ParamStore::new();
    s.push("trunk.0.weight", Tensor::randn(&[4, 3], rng));
    s.push("trunk.0.bias", Tensor::randn(&[4], rng));
    s.push("trunk.2.weight", Tensor::randn(&[2, 4], rng));
    s.push("trunk.2.bias", Tensor::randn(&[2], rng));
    s.push("log_temp", Tensor::scalar(T::from_f64(0.1f64.ln())));
    s
}

fn randomize_grads<T: Float>(s: &mut ParamStore<T>, rng: &mut ChaCha8Rng) {
    for p in s.iter_mut() {
        p.grad = Tensor::randn(p.value.dims(), rng);
    }
}

fn bits<T: Float>(t: &Tensor<T>) -> Vec<u64> {
    t.data().iter().map(|v| v.to_f64().to_bits()).collect()
}

fn assert_same_stores<T: Float>(a: &ParamStore<T>, b: &ParamStore<T>) {
    assert_eq!(a.names(), b.names());
    for (p, q) in a.iter().zip(b.iter()) {
        assert_eq!(p.value.dims(), q.value.dims(), "{}", p.name());
        assert_eq!(bits(&p.value), bits(&q.value), "{}", p.name());
    }
}

fn metadata(pairs: &[(&str, &str)]) -> BTreeMap<String, String> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

// === (a), (b): the fixture ===

#[test]
fn fixture_names_shapes_and_metadata() {
    let (tensors, meta) = load_safetensors::<f64>(fixture_path()).unwrap();
    let names: Vec<&str> = tensors.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, FIXTURE_NAMES);
    for ((_, t), dims) in tensors.iter().zip(FIXTURE_SHAPES) {
        assert_eq!(t.dims(), dims);
    }
    assert_eq!(meta, metadata(&[("format", "pt")]));
    let info = inspect(fixture_path()).unwrap();
    assert_eq!(
        info[0],
        TensorInfo {
            name: "trunk.0.weight".into(),
            dtype: "F32".into(),
            shape: vec![16, 5]
        }
    );
    assert!(info.iter().all(|i| i.dtype == "F32"));
    assert_eq!(info.len(), 6);
}

/// y = tanh(W₃ relu(W₂ relu(W₁x + b₁) + b₂) + b₃) by plain loops over `[out, in]` weights.
fn loop_forward(tensors: &[(String, Tensor<f64>)], x: &[f64]) -> Vec<f64> {
    let get = |name: &str| &tensors.iter().find(|(n, _)| n == name).unwrap().1;
    let mut h = x.to_vec();
    for j in 0..3 {
        let w = get(&format!("trunk.{}.weight", 2 * j));
        let b = get(&format!("trunk.{}.bias", 2 * j));
        let (out_f, in_f) = (w.dims()[0], w.dims()[1]);
        assert_eq!(in_f, h.len());
        let z: Vec<f64> = (0..out_f)
            .map(|o| b.data()[o] + (0..in_f).map(|i| w.row(o)[i] * h[i]).sum::<f64>())
            .collect();
        h = if j < 2 {
            z.iter().map(|v| v.max(0.0)).collect()
        } else {
            z.iter().map(|v| v.tanh()).collect()
        };
    }
    h
}

#[test]
fn fixture_forward_reproduces_recorded_outputs() {
    let (tensors, _) = load_safetensors::<f64>(fixture_path()).unwrap();
    let (inputs, outputs) = fixture_io();
    assert_eq!((inputs.len(), outputs.len()), (4, 4));
    for (x, want) in inputs.iter().zip(&outputs) {
        let y = loop_forward(&tensors, x);
        assert_eq!(y.len(), 3);
        for (a, b) in y.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{y:?} vs {want:?}");
        }
    }
    // The same weights load into a store of either precision by name.
    let mut s64 = fixture_store::<f64>();
    load_params_into(&mut s64, fixture_path()).unwrap();
    let mut s32 = fixture_store::<f32>();
    load_params_into(&mut s32, fixture_path()).unwrap();
    for ((p64, p32), (_, t)) in s64.iter().zip(s32.iter()).zip(&tensors) {
        assert_eq!(bits(&p64.value), bits(t));
        assert_eq!(bits(&p32.value), bits(t), "f32 → f64 → f32 is exact");
    }
}

// === (c): round trips ===

fn round_trip<T: Float>(seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut store = random_store::<T>(&mut rng);
    // Special values survive bit-exactly too.
    let specials = [-0.0, f64::INFINITY, f64::NEG_INFINITY, 1e-310, f64::NAN];
    store.get_mut(1).value.data_mut()[..4]
        .iter_mut()
        .zip(specials)
        .for_each(|(v, s)| *v = T::from_f64(s));
    let meta = metadata(&[("format", "pt"), ("step", "12345"), ("note", "ünïcode ✓")]);
    let path = dir.path().join("params.safetensors");
    save_params(&store, &path, &meta).unwrap();
    let (tensors, back) = load_safetensors::<T>(&path).unwrap();
    assert_eq!(back, meta);
    assert_eq!(tensors.len(), store.len());
    let mut loaded = random_store::<T>(&mut ChaCha8Rng::seed_from_u64(seed + 1));
    load_params_into(&mut loaded, &path).unwrap();
    assert_same_stores(&store, &loaded);
    assert_eq!(inspect(&path).unwrap()[0].dtype, T::DTYPE_NAME);

    // Adam state: after 3 steps, save → load into a fresh Adam, then both step identically.
    let mut adam = Adam::new(&store, AdamConfig::with_lr(0.01));
    for _ in 0..3 {
        randomize_grads(&mut store, &mut rng);
        adam.step(&mut store).unwrap();
    }
    let apath = dir.path().join("adam.safetensors");
    save_adam(&adam, &apath, &metadata(&[("run", "x")])).unwrap();
    let mut adam2 = Adam::new(&store, AdamConfig::with_lr(0.01));
    load_adam_into(&mut adam2, &apath).unwrap();
    assert_eq!(adam2.step_count(), 3);
    for ((n1, t1), (n2, t2)) in adam.state().iter().zip(&adam2.state()) {
        assert_eq!(n1, n2);
        assert_eq!(bits(t1), bits(t2), "{n1}");
    }
    let (_, ameta) = load_safetensors::<T>(&apath).unwrap();
    assert_eq!(ameta["optimizer"], "adam");
    assert_eq!(ameta["run"], "x");
    let cfg: AdamConfig = serde_json::from_str(&ameta["optimizer_config"]).unwrap();
    assert_eq!(cfg, *adam.config());
    let mut store2 = store.clone();
    randomize_grads(&mut store, &mut rng);
    for (p, q) in store2.iter_mut().zip(store.iter()) {
        p.grad = q.grad.clone();
    }
    adam.step(&mut store).unwrap();
    adam2.step(&mut store2).unwrap();
    assert_same_stores(&store, &store2);

    // SGD momentum state.
    let cfg = SgdConfig {
        lr: 0.1,
        momentum: 0.9,
        ..SgdConfig::default()
    };
    let mut sgd = Sgd::new(&store, cfg);
    randomize_grads(&mut store, &mut rng);
    sgd.step(&mut store).unwrap();
    let spath = dir.path().join("sgd.safetensors");
    save_sgd(&sgd, &spath, &BTreeMap::new()).unwrap();
    let mut sgd2 = Sgd::new(&store, cfg);
    load_sgd_into(&mut sgd2, &spath).unwrap();
    for ((_, t1), (_, t2)) in sgd.state().iter().zip(&sgd2.state()) {
        assert_eq!(bits(t1), bits(t2));
    }
    // Loading the wrong optimiser's file is refused.
    assert!(matches!(
        load_sgd_into(&mut sgd2, &apath),
        Err(Error::OptimState(_))
    ));
    // A params file has no optimiser state.
    assert!(matches!(
        load_adam_into(&mut adam2, &path),
        Err(Error::MissingTensor { name, .. }) if name == "step"
    ));

    // Nothing but the three checkpoints is left in the directory (no temporary files).
    let mut files: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(
        files,
        ["adam.safetensors", "params.safetensors", "sgd.safetensors"]
    );
}

#[test]
fn round_trip_f32_bit_exact() {
    round_trip::<f32>(1);
}

#[test]
fn round_trip_f64_bit_exact() {
    round_trip::<f64>(2);
}

#[test]
fn save_overwrites_and_combines_prefixed_networks() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let actor = random_store::<f32>(&mut rng);
    let critic = random_store::<f32>(&mut rng);
    let names: Vec<(String, &Tensor<f32>)> = actor
        .iter()
        .map(|p| (format!("actor.{}", p.name()), &p.value))
        .chain(
            critic
                .iter()
                .map(|p| (format!("critic.{}", p.name()), &p.value)),
        )
        .collect();
    let tensors: Vec<(&str, &Tensor<f32>)> = names.iter().map(|(n, t)| (n.as_str(), *t)).collect();
    let path = dir.path().join("all.safetensors");
    save_params(&actor, &path, &BTreeMap::new()).unwrap();
    save_safetensors(&path, &tensors, &BTreeMap::new()).unwrap();
    let mut a = random_store::<f32>(&mut rng);
    let mut c = random_store::<f32>(&mut rng);
    load_params_into_prefixed(&mut a, &path, "actor.").unwrap();
    load_params_into_prefixed(&mut c, &path, "critic.").unwrap();
    assert_same_stores(&actor, &a);
    assert_same_stores(&critic, &c);
    assert!(load_safetensors::<f32>(&path).unwrap().1.is_empty());
}

// === (d): every bad file gives its error ===

#[test]
fn bad_files_give_their_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let corrupt = |p: &Path| {
        let r = load_safetensors::<f32>(p);
        assert!(
            matches!(r, Err(Error::Corrupt { .. })),
            "{}: {r:?}",
            p.display()
        );
        assert!(matches!(inspect(p), Err(Error::Corrupt { .. })));
        let mut s = fixture_store::<f32>();
        assert!(matches!(
            load_params_into(&mut s, p),
            Err(Error::Corrupt { .. })
        ));
    };

    // Missing file and a directory: Io.
    let missing = d.join("nope.safetensors");
    assert!(matches!(
        load_safetensors::<f32>(&missing),
        Err(Error::Io { .. })
    ));
    assert!(matches!(inspect(&missing), Err(Error::Io { .. })));
    assert!(matches!(load_safetensors::<f32>(d), Err(Error::Io { .. })));

    corrupt(&write(d, "empty", b""));
    corrupt(&write(d, "three", &[0x13, 0x37, 0xff]));
    // Header length larger than the file.
    let mut long = 1000u64.to_le_bytes().to_vec();
    long.extend_from_slice(b"{}      ");
    corrupt(&write(d, "long", &long));
    corrupt(&write(d, "huge", &u64::MAX.to_le_bytes()));
    // A valid header whose data is truncated.
    let fixture = std::fs::read(fixture_path()).unwrap();
    corrupt(&write(d, "truncated", &fixture[..fixture.len() - 5]));
    // Extra bytes after the declared data.
    let mut extra = fixture.clone();
    extra.push(0);
    corrupt(&write(d, "extra", &extra));
    // JSON garbage, non-UTF-8 and a non-object header.
    corrupt(&write(d, "garbage", &raw_file("{\"a\": [1, 2,, }", &[])));
    corrupt(&write(
        d,
        "utf8",
        &raw_file("{\"\u{1}\"", &[])
            .iter()
            .map(|&b| if b == 1 { 0xff } else { b })
            .collect::<Vec<_>>(),
    ));
    corrupt(&write(d, "array", &raw_file("[1, 2, 3]", &[])));
    // Offsets: a gap, a size that disagrees with the shape, and offsets near u64::MAX.
    corrupt(&write(
        d,
        "gap",
        &raw_file(
            r#"{"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#,
            &[0; 8],
        ),
    ));
    corrupt(&write(
        d,
        "size",
        &raw_file(
            r#"{"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#,
            &[0; 8],
        ),
    ));
    let max = u64::MAX - 8;
    corrupt(&write(
        d,
        "too_many_bits",
        &raw_file(
            &format!(r#"{{"a":{{"dtype":"U8","shape":[{max}],"data_offsets":[0,{max}]}}}}"#),
            &[0; 8],
        ),
    ));
    // Eight tensors of 2⁶¹ − 1 bytes each: every size is valid, but the end offset plus the
    // header length overflows, which makes safetensors 0.8's own check panic in debug builds.
    let s = (1u64 << 61) - 1;
    let entries: Vec<String> = (0..8u64)
        .map(|i| {
            let (b, e) = (i * s, (i + 1) * s);
            format!(r#""t{i}":{{"dtype":"U8","shape":[{s}],"data_offsets":[{b},{e}]}}"#)
        })
        .collect();
    corrupt(&write(
        d,
        "offset_overflow",
        &raw_file(&format!("{{{}}}", entries.join(",")), &[0; 8]),
    ));
    // Rank above 4 is listed by `inspect` but refused on load.
    let rank5 = write(
        d,
        "rank5",
        &raw_file(
            r#"{"a":{"dtype":"F32","shape":[1,1,1,1,1],"data_offsets":[0,4]}}"#,
            &[0; 4],
        ),
    );
    assert_eq!(inspect(&rank5).unwrap()[0].shape, [1, 1, 1, 1, 1]);
    assert!(matches!(
        load_safetensors::<f32>(&rank5),
        Err(Error::Corrupt { .. })
    ));

    // Missing tensor and wrong shape, against the fixture; the store is left unchanged.
    let mut s = fixture_store::<f64>();
    s.push("trunk.6.weight", Tensor::ones(&[1, 3]));
    let r = load_params_into(&mut s, fixture_path());
    assert!(
        matches!(&r, Err(Error::MissingTensor { name, .. }) if name == "trunk.6.weight"),
        "{r:?}"
    );
    assert!(
        s.iter()
            .all(|p| p.value.data().iter().all(|&v| v == 0.0 || v == 1.0))
    );
    let mut s = ParamStore::<f64>::new();
    s.push("trunk.0.weight", Tensor::zeros(&[5, 16]));
    let r = load_params_into(&mut s, fixture_path());
    assert!(
        matches!(&r, Err(Error::TensorShape { found, expected, .. }) if found == &[16, 5] && expected == &[5, 16]),
        "{r:?}"
    );

    // An I64 tensor written by hand: unsupported dtype, but only when it is needed.
    let i64_file = raw_file(
        r#"{"__metadata__":{"format":"pt"},"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"num_batches_tracked":{"dtype":"I64","shape":[],"data_offsets":[8,16]}}"#,
        &[0, 0, 128, 63, 0, 0, 0, 64, 7, 0, 0, 0, 0, 0, 0, 0],
    );
    let p = write(d, "i64", &i64_file);
    let r = load_safetensors::<f32>(&p);
    assert!(
        matches!(&r, Err(Error::TensorDtype { name, found, .. }) if name == "num_batches_tracked" && found == "I64"),
        "{r:?}"
    );
    assert_eq!(inspect(&p).unwrap()[1].dtype, "I64");
    let mut s = ParamStore::<f32>::new();
    s.push("w", Tensor::zeros(&[2]));
    load_params_into(&mut s, &p).unwrap();
    assert_eq!(s.get(0).value.data(), &[1.0, 2.0]);
    let mut s = ParamStore::<f32>::new();
    s.push("num_batches_tracked", Tensor::zeros(&[]));
    assert!(matches!(
        load_params_into(&mut s, &p),
        Err(Error::TensorDtype { .. })
    ));

    // Saving: duplicate or reserved names, and an unwritable directory.
    let t = Tensor::<f32>::zeros(&[1]);
    let out = d.join("out.safetensors");
    let e = save_safetensors(&out, &[("a", &t), ("a", &t)], &BTreeMap::new());
    assert!(matches!(e, Err(Error::TensorName { .. })));
    let e = save_safetensors(&out, &[("__metadata__", &t)], &BTreeMap::new());
    assert!(matches!(e, Err(Error::TensorName { .. })));
    assert!(!out.exists());
    let e = save_safetensors(
        d.join("no/such/dir/x.safetensors"),
        &[("a", &t)],
        &BTreeMap::new(),
    );
    assert!(matches!(e, Err(Error::Io { .. })));
}

#[test]
fn half_precision_tensors_are_converted() {
    let dir = tempfile::tempdir().unwrap();
    // F16 [1, -2, 0.5], BF16 [1, -2.5].
    let data = [0x00, 0x3c, 0x00, 0xc0, 0x00, 0x38, 0x80, 0x3f, 0x20, 0xc0];
    let p = write(
        dir.path(),
        "half",
        &raw_file(
            r#"{"h":{"dtype":"F16","shape":[3],"data_offsets":[0,6]},"b":{"dtype":"BF16","shape":[2],"data_offsets":[6,10]}}"#,
            &data,
        ),
    );
    let (t, _) = load_safetensors::<f64>(&p).unwrap();
    assert_eq!(t[0].0, "h");
    assert_eq!(t[0].1.data(), &[1.0, -2.0, 0.5]);
    assert_eq!(t[1].1.data(), &[1.0, -2.5]);
    // F64 converts to f32 by rounding.
    let p = write(
        dir.path(),
        "f64",
        &raw_file(
            r#"{"x":{"dtype":"F64","shape":[1],"data_offsets":[0,8]}}"#,
            &0.1f64.to_le_bytes(),
        ),
    );
    assert_eq!(
        load_safetensors::<f32>(&p).unwrap().0[0].1.data(),
        &[0.1f32]
    );
}

// === (e): fuzzing never panics ===

#[test]
fn fuzzed_bytes_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("fuzz.safetensors");
    let mut rng = ChaCha8Rng::seed_from_u64(0xf022);
    let fixture = std::fs::read(fixture_path()).unwrap();
    let try_load = |bytes: &[u8]| -> bool {
        std::fs::write(&p, bytes).unwrap();
        let ok = load_safetensors::<f32>(&p).is_ok();
        let _ = inspect(&p);
        let mut s = fixture_store::<f64>();
        let _ = load_params_into(&mut s, &p);
        ok
    };
    let mut loaded = 0;
    for i in 0..2000 {
        let len = rng.random_range(0..96usize);
        let mut bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        if i % 2 == 0 && len >= 8 {
            // A plausible header length, so the JSON parser sees the rest.
            let n = rng.random_range(0..=(len as u64 - 8) + 2);
            bytes[..8].copy_from_slice(&n.to_le_bytes());
            if len > 8 {
                bytes[8] = b'{';
            }
        }
        loaded += usize::from(try_load(&bytes));
    }
    let mut mutated_ok = 0;
    for i in 0..2000 {
        let mut bytes = fixture.clone();
        match i % 4 {
            0 => bytes.truncate(rng.random_range(0..fixture.len())),
            1 => {
                // Mutate the header, where it matters most.
                let at = rng.random_range(0..(8 + 400).min(fixture.len()));
                bytes[at] = rng.random();
            }
            2 => {
                let at = rng.random_range(0..fixture.len());
                bytes[at] = rng.random();
            }
            _ => {
                let at = rng.random_range(0..fixture.len());
                bytes[at] ^= 1 << rng.random_range(0..8u32);
            }
        }
        mutated_ok += usize::from(try_load(&bytes));
    }
    // Mutations of the data section still load; random bytes essentially never do.
    assert!(
        mutated_ok > 500,
        "{mutated_ok} of 2000 mutated files loaded"
    );
    assert!(loaded < 20, "{loaded} random files loaded");
}

// === The optimisers' hot path ===

#[test]
fn optimiser_steps_do_not_allocate() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut store = random_store::<f32>(&mut rng);
    randomize_grads(&mut store, &mut rng);
    let decoupled = AdamConfig {
        weight_decay: 0.01,
        decoupled: true,
        ..AdamConfig::default()
    };
    let mut adams = [
        Adam::new(&store, AdamConfig::default()),
        Adam::new(&store, decoupled),
    ];
    let nesterov = SgdConfig {
        momentum: 0.9,
        nesterov: true,
        ..SgdConfig::default()
    };
    let mut sgd = Sgd::new(&store, nesterov);
    let before = allocations();
    for _ in 0..10 {
        for adam in &mut adams {
            adam.step(&mut store).unwrap();
        }
        sgd.step(&mut store).unwrap();
        autodiff::nn::optim::clip_grad_norm(&mut store, 0.5);
        autodiff::nn::optim::clip_grad_value(&mut store, 0.1);
    }
    assert_eq!(allocations() - before, 0, "heap allocations inside step");
    // The counter does see allocations.
    std::hint::black_box(Vec::<u8>::with_capacity(16));
    assert!(allocations() > before);
    assert_eq!(adams[0].step_count(), 10);
}

// === The fixture through the real `Mlp` ===

/// The PyTorch-layout file loads unchanged into an `Mlp` built with the same architecture, and
/// both the tape forward pass and the tape-free inference path reproduce the recorded outputs.
#[test]
fn torch_fixture_loads_into_mlp_and_reproduces_outputs() {
    use autodiff::{Activation, Mlp, MlpConfig, Tape, Tensor, load_params_into};
    use rand::SeedableRng;
    let config = MlpConfig {
        input_dim: 5,
        hidden_dim: 16,
        hidden_depth: 2,
        output_dim: 3,
        activation: Activation::Relu,
        output_activation: Activation::Tanh,
        init: autodiff::Init::TorchDefault,
    };
    let (inputs, outputs) = fixture_io();
    for precision in ["f32", "f64"] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
        if precision == "f64" {
            let mut mlp = Mlp::<f64>::new("trunk", config.clone(), &mut rng);
            load_params_into(mlp.params_mut(), fixture_path()).unwrap();
            let x = Tensor::from_vec(inputs.concat(), &[inputs.len(), 5]).unwrap();
            let tape = Tape::new();
            let y = mlp.forward(&tape, tape.constant(&x)).value();
            let y2 = mlp.predict(&x);
            for (r, want) in outputs.iter().enumerate() {
                for (c, &w) in want.iter().enumerate() {
                    assert!((y.data()[r * 3 + c] - w).abs() < 1e-12, "f64 tape row {r}");
                    assert!(
                        (y2.data()[r * 3 + c] - w).abs() < 1e-12,
                        "f64 predict row {r}"
                    );
                }
            }
        } else {
            let mut mlp = Mlp::<f32>::new("trunk", config.clone(), &mut rng);
            load_params_into(mlp.params_mut(), fixture_path()).unwrap();
            let flat: Vec<f32> = inputs.concat().iter().map(|&v| v as f32).collect();
            let x = Tensor::from_vec(flat, &[inputs.len(), 5]).unwrap();
            let tape = Tape::new();
            let y = mlp.forward(&tape, tape.constant(&x)).value();
            let mut one = vec![0f32; 3];
            let mut scratch = autodiff::MlpScratch::default();
            for (r, want) in outputs.iter().enumerate() {
                mlp.predict_into(x.row(r), 1, &mut one, &mut scratch);
                for (c, &w) in want.iter().enumerate() {
                    assert!(
                        (y.data()[r * 3 + c] as f64 - w).abs() < 1e-6,
                        "f32 tape row {r}"
                    );
                    assert!((one[c] as f64 - w).abs() < 1e-6, "f32 batch-1 row {r}");
                }
            }
        }
    }
}
