//! Frames through shared memory: an optional fast path of the protocol. An env whose hello
//! says `shared_frames: true` is offered a file the client made (`frames`, with its path
//! and size); the env maps it, answers `ready`, and from then on writes each observation's
//! pixels into it before it replies, sending the observation's other fields as usual with
//! `shared` set and the pixel fields empty. The client reads the pixels out of its own
//! mapping after the reply arrives. A frame then crosses with one copy on each side
//! instead of four and two trips through the kernel.
//!
//! Layout for a W×H camera, n = W·H: RGB at byte 0 (3n bytes), f32 little-endian depth at
//! 3n (4n), u32 little-endian semantics at 7n (4n, when `shared.semantic`): 11n bytes.
//!
//! The file is the two processes' alone: the client creates it (exclusive, mode 0600, in
//! `/dev/shm` when there is one, else the temporary directory) and removes its name once
//! the env has mapped it; the mapping lives until both close it.

use crate::oracle::env::Frame;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// What an observation sent through the shared file holds there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SharedFrames {
    pub semantic: bool,
}

/// The bytes the shared file needs for a camera of `width`×`height`.
pub fn file_bytes(width: u32, height: u32) -> u64 {
    11 * width as u64 * height as u64
}

/// An observation's RGB, depth and semantic bytes, borrowed from the shared file.
pub type Planes<'a> = (&'a [u8], &'a [u8], &'a [u8]);

/// A mapped frame file.
pub struct FrameFile {
    map: memmap2::MmapMut,
}

impl FrameFile {
    /// Creates a new file of `bytes` and maps it; the path goes to the env in `frames`.
    pub fn create(bytes: u64) -> std::io::Result<(FrameFile, PathBuf)> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let dir = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
        let path = dir.join(format!("histnav-frames-{}-{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed)));
        let mut o = std::fs::OpenOptions::new();
        o.read(true).write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
        let file = o.open(&path)?;
        let mapped = file.set_len(bytes).and_then(|()| Self::map(&file));
        match mapped {
            Ok(f) => Ok((f, path)),
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                Err(e)
            }
        }
    }

    /// Maps the file the client named (the env's side); it must hold `bytes`.
    pub fn open(path: &Path, bytes: u64) -> std::io::Result<FrameFile> {
        let file = std::fs::OpenOptions::new().read(true).write(true).open(path)?;
        let len = file.metadata()?.len();
        if len < bytes {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("the file holds {len} bytes, not {bytes}")));
        }
        Self::map(&file)
    }

    fn map(file: &std::fs::File) -> std::io::Result<FrameFile> {
        // SAFETY: the file is shared by exactly two processes that take turns: the env
        // writes a frame only between a request and its reply, the client reads it only
        // after the reply and before its next request (the pipe orders them). Neither
        // truncates it while mapped.
        let map = unsafe { memmap2::MmapMut::map_mut(file)? };
        Ok(FrameFile { map })
    }

    /// Writes a frame's pixels (the env's side); what the observation says of them.
    pub fn write(&mut self, f: &Frame) -> Result<SharedFrames, String> {
        let n = f.width as usize * f.height as usize;
        if (self.map.len() as u64) < file_bytes(f.width, f.height) {
            return Err(format!("a {}×{} frame does not fit the shared file of {} bytes", f.width, f.height, self.map.len()));
        }
        self.map[..3 * n].copy_from_slice(&f.rgb);
        self.map[3 * n..7 * n].copy_from_slice(&super::messages::le_bytes(&f.depth));
        if let Some(s) = &f.semantic {
            self.map[7 * n..11 * n].copy_from_slice(&super::messages::le_bytes(s));
        }
        Ok(SharedFrames { semantic: f.semantic.is_some() })
    }

    /// The pixels of a `width`×`height` observation (the client's side): RGB, depth and
    /// semantic bytes.
    pub fn read(&self, width: u32, height: u32, shared: SharedFrames) -> Result<Planes<'_>, String> {
        let n = width as usize * height as usize;
        if (self.map.len() as u64) < file_bytes(width, height) {
            return Err(format!("an observation of {width}×{height} does not fit the shared file of {} bytes", self.map.len()));
        }
        let semantic = if shared.semantic { &self.map[7 * n..11 * n] } else { &[][..] };
        Ok((&self.map[..3 * n], &self.map[3 * n..7 * n], semantic))
    }
}
