//! ONNX models through ONNX Runtime (`ort`, `load-dynamic`: the library comes from the
//! `onnxruntime` wheel on PyPI, found through `ORT_DYLIB_PATH`; nothing is downloaded).
//!
//! Three models, each behind its oracle trait and recorded like every other oracle:
//! - [`detector`]: a YOLO-family COCO detector (`--detector onnx:PATH`);
//! - [`segmenter`]: Mobile-SAM, image encoder + box-prompted mask decoder
//!   (`--segmenter onnx:ENCODER,DECODER`);
//! - [`pointnav`]: a PointNav policy such as VER (`--pointnav onnx:PATH`).
//!
//! Each module keeps its pre- and post-processing in pure functions with unit tests of
//! their own; the sessions only move tensors. One ONNX Runtime environment per process (a
//! second one is not allowed), shared through a `OnceLock`. Sessions run on
//! [`OnnxOptions::intra_threads`] intra-op threads (1 by default, so episodes in parallel
//! do not oversubscribe the cores) and on the CPU or CUDA execution provider.
//!
//! A model is loaded once per run and worker thread, not once per episode: the models are
//! stateless (a PointNav policy's recurrent state travels in its requests), so an episode
//! takes a loaded instance from [`pool`] and gives it back when it ends.

pub mod detector;
pub mod pointnav;
pub mod pool;
pub mod segmenter;

pub use detector::{coco_category, decode, iou, nms, Candidate, Letterbox, OnnxDetector};
pub use pointnav::OnnxPointNav;
pub use segmenter::OnnxSegmenter;

use crate::oracle::OracleError;
use std::path::Path;
use std::sync::OnceLock;

/// The process's ONNX Runtime environment, or why there is none.
pub fn environment() -> Result<&'static ort::environment::Environment, OracleError> {
    static ENV: OnceLock<Result<ort::environment::Environment, NoRuntime>> = OnceLock::new();
    ENV.get_or_init(|| {
        let path = std::env::var("ORT_DYLIB_PATH").map_err(|_| NoRuntime::NotSet)?;
        if !Path::new(&path).is_file() {
            return Err(NoRuntime::NoFile { path });
        }
        ort::init_from(&path)
            .map_err(|e| NoRuntime::Load { path: path.clone(), reason: e.to_string() })?
            .build()
            .map_err(|e| NoRuntime::Build { reason: e.to_string() })
    })
    .as_ref()
    .map_err(|e| OracleError::Unavailable(e.to_string()))
}

/// Why the process has no ONNX Runtime (kept for the process's life: it is looked for once).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NoRuntime {
    #[error("ONNX Runtime not found: set ORT_DYLIB_PATH to libonnxruntime.so.1.31.1 (pip install onnxruntime==1.31.1; the file is in site-packages/onnxruntime/capi/)")]
    NotSet,
    #[error("ORT_DYLIB_PATH={path}: no such file")]
    NoFile { path: String },
    #[error("cannot load ONNX Runtime from {path}: {reason}")]
    Load { path: String, reason: String },
    #[error("ONNX Runtime environment: {reason}")]
    Build { reason: String },
}

/// Where and how ONNX sessions run (`--onnx-threads`, `--onnx-provider`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OnnxOptions {
    pub intra_threads: usize,
    pub provider: Provider,
}

impl Default for OnnxOptions {
    fn default() -> Self {
        OnnxOptions { intra_threads: 1, provider: Provider::Cpu }
    }
}

/// An ONNX Runtime execution provider.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Provider {
    Cpu,
    /// NVIDIA GPUs: needs an ONNX Runtime built with CUDA (the `onnxruntime-gpu` wheel). A
    /// model's id, hence its request keys, says `+cuda`: its answers may differ from the
    /// CPU's in the last bits.
    Cuda,
}

/// The options every session of this process is made with; set once, before the first
/// model loads ([`set_options`]).
static OPTIONS: std::sync::Mutex<OnnxOptions> = std::sync::Mutex::new(OnnxOptions { intra_threads: 1, provider: Provider::Cpu });

/// Sets how the models of this process run (the CLI does, from its options, before any
/// model loads).
pub fn set_options(o: OnnxOptions) {
    *OPTIONS.lock().unwrap_or_else(|e| e.into_inner()) = o;
}

pub fn options() -> OnnxOptions {
    *OPTIONS.lock().unwrap_or_else(|e| e.into_inner())
}

/// A loaded model: its session and the first 16 hex digits of the file's sha256 (the model
/// part of every request key, so a different export never answers from an old trace).
pub(crate) struct Model {
    pub session: ort::session::Session,
    pub sha16: String,
}

/// The failure of a model named by its role and file.
pub(crate) fn failure(role: &str, path: &Path, message: impl std::fmt::Display) -> OracleError {
    OracleError::Failed { oracle: format!("{role} {}", path.display()), message: message.to_string() }
}

pub(crate) fn load(role: &str, path: &Path) -> Result<Model, OracleError> {
    let env = environment()?;
    let opts = options();
    let bytes = std::fs::read(path).map_err(|e| failure(role, path, e))?;
    let mut builder = ort::session::Session::builder(env)
        .map_err(|e| failure(role, path, e))?
        .with_intra_threads(opts.intra_threads)
        .map_err(|e| failure(role, path, e))?;
    if opts.provider == Provider::Cuda {
        builder = builder
            .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
            .map_err(|e| failure(role, path, format!("the CUDA execution provider is not available ({e}); install the onnxruntime-gpu wheel and point ORT_DYLIB_PATH at its library")))?;
    }
    let session = builder.commit_from_memory(&bytes).map_err(|e| failure(role, path, e))?;
    tracing::debug!(role, path = %path.display(), threads = opts.intra_threads, provider = ?opts.provider, "loaded an ONNX model");
    let mut sha16 = crate::math::sha256_hex(&bytes)[..16].to_string();
    if opts.provider == Provider::Cuda {
        sha16.push_str("+cuda");
    }
    Ok(Model { session, sha16 })
}

/// The static dimensions of a model input (dynamic ones as -1), or an error naming it.
pub(crate) fn input_shape(m: &Model, name: &str, role: &str, path: &Path) -> Result<Vec<i64>, OracleError> {
    m.session
        .inputs()
        .iter()
        .find(|i| i.name() == name)
        .and_then(|i| i.dtype().tensor_shape().map(|s| s.iter().copied().collect()))
        .ok_or_else(|| failure(role, path, format!("the model has no tensor input `{name}`")))
}
