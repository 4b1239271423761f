//! ONNX model registry and inference through `ort` (load-dynamic). libonnxruntime 1.31 comes
//! from the PyPI `onnxruntime` wheel: `ORT_DYLIB_PATH`, else the project's `.venv`.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use ort::value::TensorRef;
use serde::Deserialize;
use thiserror::Error;

/// Errors from loading or running models.
#[derive(Debug, Error)]
pub enum InferError {
    /// libonnxruntime could not be found or loaded.
    #[error("cannot load ONNX Runtime ({0}); install it with `make test` (it creates .venv) or point ORT_DYLIB_PATH at libonnxruntime.so 1.31")]
    Runtime(String),
    /// No manifest, or the model is not in it.
    #[error("model '{name}' is not in {manifest}; list models with `jq .models[].name {manifest}` or pass --model")]
    UnknownModel {
        /// Name.
        name: String,
        /// The manifest searched.
        manifest: PathBuf,
    },
    /// The manifest cannot be read.
    #[error("{path}: {message}; set CREASE_MODELS to the folder holding manifest.json")]
    Manifest {
        /// The file.
        path: PathBuf,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// The model file is missing or does not match its checksum.
    #[error("{path}: {message}; restore it from git (git checkout models/) or retrain it (training/README.md)")]
    ModelFile {
        /// The file.
        path: PathBuf,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// Running the model failed.
    #[error("model '{name}': {message}")]
    Run {
        /// Name.
        name: String,
        /// What is wrong, and how to fix it.
        message: String,
    },
    /// The manifest's representation contract is not one this build can produce.
    #[error("model '{name}': {message}")]
    Representation {
        /// Name.
        name: String,
        /// What is wrong, and how to fix it.
        message: String,
    },
}

/// A manifest entry (the fields inference needs).
#[derive(Debug, Clone, Deserialize)]
pub struct ModelEntry {
    /// Model name.
    pub name: String,
    /// Model version.
    pub version: String,
    /// ONNX file, relative to the manifest.
    pub file: String,
    /// SHA-256 of the file.
    pub sha256: String,
    /// Representation contract.
    pub representation: serde_json::Value,
    /// Golden input/output files.
    #[serde(default)]
    pub golden: Option<serde_json::Value>,
}

#[derive(Deserialize)]
struct Manifest {
    models: Vec<ModelEntry>,
}

/// The models folder: `CREASE_MODELS`, else `./models`, else `models/` beside the executable's
/// ancestors (so `target/release/crease` finds the repository's models).
pub fn models_dir() -> PathBuf {
    if let Ok(d) = std::env::var("CREASE_MODELS") {
        return PathBuf::from(d);
    }
    let local = PathBuf::from("models");
    if local.join("manifest.json").exists() {
        return local;
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1) {
            if dir.join("models/manifest.json").exists() {
                return dir.join("models");
            }
        }
    }
    local
}

/// Looks up `name` in `dir/manifest.json`.
pub fn entry(dir: &Path, name: &str) -> Result<ModelEntry, InferError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|e| InferError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let m: Manifest = serde_json::from_str(&text).map_err(|e| InferError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    })?;
    m.models
        .into_iter()
        .find(|e| e.name == name)
        .ok_or(InferError::UnknownModel {
            name: name.into(),
            manifest: path,
        })
}

fn find_runtime() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    let roots: Vec<PathBuf> = std::env::current_exe()
        .ok()
        .map(|e| e.ancestors().map(Path::to_path_buf).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .chain(std::env::current_dir().ok())
        .collect();
    for root in roots {
        let Ok(libs) = std::fs::read_dir(root.join(".venv/lib")) else {
            continue;
        };
        for py in libs.flatten() {
            let capi = py.path().join("site-packages/onnxruntime/capi");
            if let Ok(files) = std::fs::read_dir(&capi) {
                for f in files.flatten() {
                    let n = f.file_name().to_string_lossy().into_owned();
                    if n.starts_with("libonnxruntime.so.") {
                        return Some(f.path());
                    }
                }
            }
        }
    }
    None
}

fn environment() -> Result<&'static ort::environment::Environment, InferError> {
    static ENV: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();
    ENV.get_or_init(|| {
        let lib = find_runtime().ok_or("libonnxruntime.so not found")?;
        let b = ort::init_from(&lib).map_err(|e| format!("{}: {e}", lib.display()))?;
        b.with_name("crease").build().map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(|e| InferError::Runtime(e.clone()))
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    let d = sha2::Sha256::digest(bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// A loaded model; `run` is serialised, the runtime itself uses several threads.
pub struct Model {
    /// Manifest entry.
    pub entry: ModelEntry,
    session: Mutex<Session>,
}

impl Model {
    /// Loads `name` from `dir`, checking the file's checksum first.
    pub fn load(dir: &Path, name: &str) -> Result<Self, InferError> {
        let entry = entry(dir, name)?;
        let path = dir.join(&entry.file);
        let bytes = std::fs::read(&path).map_err(|e| InferError::ModelFile {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let got = sha256_hex(&bytes);
        if got != entry.sha256 {
            return Err(InferError::ModelFile {
                path,
                message: format!(
                    "sha256 {got} does not match the manifest's {}",
                    entry.sha256
                ),
            });
        }
        let env = environment()?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let builder = Session::builder(env).map_err(|e| InferError::Runtime(e.to_string()))?;
        let mut builder = builder
            .with_intra_threads(threads)
            .map_err(|e| InferError::Runtime(e.to_string()))?;
        // Between runs the caller builds the next batch's maps on the same cores, and runtime
        // threads left spinning would take them: sharpness took 17.4 s with spinning and
        // 15.5–16.1 s without on 100,000 points. The U-Net's runs are long (92% of its time)
        // and it was 2–3% faster with spinning (docs/results.md).
        let spin =
            entry.representation.get("name").and_then(|n| n.as_str()) == Some("sparse-heightmap");
        builder = builder
            .with_intra_op_spinning(spin)
            .map_err(|e| InferError::Runtime(e.to_string()))?;
        let session = builder
            .commit_from_memory(&bytes)
            .map_err(|e| InferError::ModelFile {
                path,
                message: format!("not a valid ONNX model: {e}"),
            })?;
        Ok(Self {
            entry,
            session: Mutex::new(session),
        })
    }

    /// Runs the model on `input` of `shape`, returning the first output's values.
    pub fn run(&self, shape: &[usize], input: &[f32]) -> Result<Vec<f32>, InferError> {
        let err = |e: ort::Error| InferError::Run {
            name: self.entry.name.clone(),
            message: e.to_string(),
        };
        let tensor = TensorRef::from_array_view((shape.to_vec(), input)).map_err(err)?;
        let mut s = self.session.lock().unwrap_or_else(|p| p.into_inner());
        let out = s.run(ort::inputs![tensor]).map_err(err)?;
        let (_, v) = out[0].try_extract_tensor::<f32>().map_err(err)?;
        Ok(v.to_vec())
    }
}

/// Loads `name` from [`models_dir`] once per process and shares it.
pub fn cached(name: &str) -> Result<std::sync::Arc<Model>, InferError> {
    static CACHE: OnceLock<Mutex<std::collections::HashMap<String, std::sync::Arc<Model>>>> =
        OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(m) = cache.lock().unwrap_or_else(|p| p.into_inner()).get(name) {
        return Ok(m.clone());
    }
    let m = std::sync::Arc::new(Model::load(&models_dir(), name)?);
    cache
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .insert(name.to_string(), m.clone());
    Ok(m)
}

/// Every model in the manifest of [`models_dir`] (empty when there is none).
pub fn list() -> Vec<ModelEntry> {
    let path = models_dir().join("manifest.json");
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<Manifest>(&t).ok())
        .map(|m| m.models)
        .unwrap_or_default()
}

/// Loads every model in the manifest (once per process); one message per model that fails,
/// or one for a missing or empty manifest.
pub fn check_all() -> Vec<String> {
    let models = list();
    if models.is_empty() {
        return vec![format!(
            "no models in {}; set CREASE_MODELS to the folder holding manifest.json",
            models_dir().join("manifest.json").display()
        )];
    }
    models
        .iter()
        .filter_map(|e| {
            cached(&e.name)
                .err()
                .map(|err| format!("model {}: {err}", e.name))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The manifest ships with the repository: no path in it may name this machine.
    #[test]
    fn regression_manifest_paths_are_relative_to_the_repository() {
        fn walk(v: &serde_json::Value, bad: &mut Vec<String>) {
            match v {
                serde_json::Value::String(s) if Path::new(s).is_absolute() => bad.push(s.clone()),
                serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, bad)),
                serde_json::Value::Object(o) => o.values().for_each(|x| walk(x, bad)),
                _ => {}
            }
        }
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/manifest.json");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let mut bad = Vec::new();
        walk(&v, &mut bad);
        assert!(
            bad.is_empty(),
            "absolute paths in models/manifest.json: {bad:?}"
        );
    }

    /// Rust inference must match the PyTorch outputs stored beside each model.
    #[test]
    fn every_model_matches_its_golden_outputs() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
        let models = {
            let text = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
            serde_json::from_str::<Manifest>(&text).unwrap().models
        };
        for e in models {
            let golden = e.golden.clone().expect("every model ships golden files");
            let read = |k: &str| {
                crate::io::npy::read_f32(
                    &std::fs::read(dir.join(golden[k].as_str().unwrap())).unwrap(),
                )
                .unwrap()
            };
            let (shape, input) = read("input");
            let (_, want) = read("output");
            let m = Model::load(&dir, &e.name).unwrap_or_else(|err| panic!("{err}"));
            let got = m.run(&shape, &input).unwrap();
            assert_eq!(got.len(), want.len());
            let worst = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(worst <= 1e-4, "{}: max abs difference {worst}", e.name);
        }
    }

    #[test]
    fn missing_or_corrupt_models_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("manifest.json"), r#"{"models":[{"name":"m","version":"1","file":"m.onnx","sha256":"00","representation":{}}]}"#).unwrap();
        let e = Model::load(d.path(), "m").err().unwrap().to_string();
        assert!(e.contains("m.onnx") && e.contains("retrain"), "{e}");
        std::fs::write(d.path().join("m.onnx"), b"junk").unwrap();
        let e = Model::load(d.path(), "m").err().unwrap().to_string();
        assert!(e.contains("sha256"), "{e}");
        let e = Model::load(d.path(), "other").err().unwrap().to_string();
        assert!(e.contains("'other'"), "{e}");
    }
}
