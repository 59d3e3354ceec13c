//! The sensor frame: what every observation carries and every image-taking oracle is
//! shown (RGB, z-depth, the world's semantics for simulated oracles), with the image hash
//! request keys are made of, computed once per frame.

use serde::{Deserialize, Serialize};
use std::any::Any;
use std::sync::{Arc, OnceLock};

/// One sensor frame. Depth is z-depth in metres, clipped to `[min_depth, max_depth]` as
/// Habitat's depth sensor reports it (no return → `max_depth`); a value of 0 marks a hole
/// (some real sensors and bridges report them; the builtin simulator never does).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    /// Per-pixel semantics ([`crate::sim::category::Semantic::encode`]); only simulated
    /// oracles read it, the agent never does.
    pub semantic: Option<Vec<u32>>,
    #[serde(skip)]
    rgb_sha: OnceLock<[u8; 32]>,
    #[serde(skip)]
    depth_sha: OnceLock<[u8; 32]>,
    /// Work derived from these pixels ahead of their use, by whoever reads the frame
    /// (a replay's read-ahead thread runs the obstacle map's depth pass here). The
    /// boundary does not know its type: one slot, taken by type.
    #[serde(skip)]
    ahead: OnceLock<Arc<dyn Any + Send + Sync>>,
}

/// The semantic code of pixels drawn onto an image by whoever sends it (the red box of a
/// verification request): the perception stand-in of a mark, so that a simulated oracle
/// sees the mark exactly where the live model sees it. Every other code is the world's.
pub const SEMANTIC_MARK: u32 = 6 << 24;

/// The image hash of request keys: sha256 of width and height (u32 little-endian) and the
/// row-major RGB pixels.
pub fn image_sha256(width: u32, height: u32, rgb: &[u8]) -> [u8; 32] {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(width.to_le_bytes());
    h.update(height.to_le_bytes());
    h.update(rgb);
    h.finalize().into()
}

impl Frame {
    pub fn new(width: u32, height: u32, rgb: Vec<u8>, depth: Vec<f32>, semantic: Option<Vec<u32>>) -> Self {
        Frame { width, height, rgb, depth, semantic, rgb_sha: OnceLock::new(), depth_sha: OnceLock::new(), ahead: OnceLock::new() }
    }
    pub fn blank(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Frame::new(width, height, vec![0; n * 3], vec![0.0; n], Some(vec![0; n]))
    }
    /// sha256 of the raw RGB pixels (not of any compressed encoding), with the size in
    /// front ([`image_sha256`]): the image part of every request key. Computed once per
    /// frame.
    pub fn rgb_sha256(&self) -> [u8; 32] {
        *self.rgb_sha.get_or_init(|| image_sha256(self.width, self.height, &self.rgb))
    }
    /// The frame, its image hash known already: a replayed frame whose trace recorded the
    /// hash of these very pixels (checked by a verified read), so it is not hashed again.
    pub fn with_rgb_sha256(self, sha: [u8; 32]) -> Self {
        let _ = self.rgb_sha.set(sha);
        self
    }
    pub fn rgb_sha256_hex(&self) -> String {
        hex::encode(self.rgb_sha256())
    }
    /// sha256 of the raw depth (f32 little-endian, with the size in front): the input part
    /// of a PointNav policy's request key. Computed once per frame.
    pub fn depth_sha256_hex(&self) -> String {
        hex::encode(self.depth_sha.get_or_init(|| {
            use sha2::Digest;
            let mut h = sha2::Sha256::new();
            h.update(self.width.to_le_bytes());
            h.update(self.height.to_le_bytes());
            for d in &self.depth {
                h.update(d.to_le_bytes());
            }
            h.finalize().into()
        }))
    }
    /// Resets the cached pixel hashes after the pixels were rewritten in place.
    pub fn invalidate(&mut self) {
        self.rgb_sha = OnceLock::new();
        self.depth_sha = OnceLock::new();
        self.ahead = OnceLock::new();
    }
    /// Runs `work` on this frame now, ahead of its use, and keeps the result (once: a
    /// frame that holds a result already keeps it). `work` must be a pure function of the
    /// frame, so a result computed ahead equals the one its user would compute.
    pub fn prepare_ahead<T: Any + Send + Sync>(&self, work: impl FnOnce(&Frame) -> T) {
        self.ahead.get_or_init(|| Arc::new(work(self)));
    }
    /// The result computed ahead, if it is a `T`.
    pub fn ahead<T: Any>(&self) -> Option<&T> {
        self.ahead.get()?.downcast_ref::<T>()
    }
}
