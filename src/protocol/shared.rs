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
//! the env has mapped it. The env maps it; the client reads it with `pread` and never
//! maps it, so no env can fault histnav by shrinking the file: a short read is an env
//! error.

use crate::oracle::frame::Frame;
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

/// The env's side of the frame file: mapped, written in place.
pub struct FrameFile {
    map: memmap2::MmapMut,
}

/// The client's side of the frame file: read with `pread`, never mapped, so an env that
/// shrinks the file under it gives a short read — an env error — instead of a SIGBUS.
pub struct FrameReader {
    file: std::fs::File,
    bytes: u64,
}

/// The planes of one observation, read out of the shared file.
pub struct OwnedPlanes {
    pub rgb: Vec<u8>,
    pub depth: Vec<u8>,
    pub semantic: Vec<u8>,
}

impl FrameReader {
    /// Creates a new file of `bytes` for the env to map; the path goes to the env in
    /// `frames`.
    pub fn create(bytes: u64) -> std::io::Result<(FrameReader, PathBuf)> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let dir = if Path::new("/dev/shm").is_dir() { PathBuf::from("/dev/shm") } else { std::env::temp_dir() };
        let path = dir.join(format!("histnav-frames-{}-{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed)));
        let mut o = std::fs::OpenOptions::new();
        o.read(true).write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::mode(&mut o, 0o600);
        let file = o.open(&path)?;
        match file.set_len(bytes) {
            Ok(()) => Ok((FrameReader { file, bytes }, path)),
            Err(e) => {
                let _ = std::fs::remove_file(&path);
                Err(e)
            }
        }
    }

    /// The pixels of a `width`×`height` observation: RGB, depth and semantic bytes. A file
    /// the env made shorter than the frame is an error naming what is missing.
    pub fn read(&self, width: u32, height: u32, shared: SharedFrames) -> Result<OwnedPlanes, SharedFramesError> {
        let n = width as usize * height as usize;
        let need = if shared.semantic { file_bytes(width, height) } else { 7 * n as u64 };
        if self.bytes < need {
            return Err(SharedFramesError::DoesNotFit { width, height, file_bytes: self.bytes });
        }
        let at = |offset: usize, len: usize| -> Result<Vec<u8>, SharedFramesError> {
            let mut buf = vec![0u8; len];
            read_exact_at(&self.file, &mut buf, offset as u64).map_err(|e| SharedFramesError::Truncated {
                holds: self.file.metadata().map(|m| m.len().to_string()).unwrap_or_else(|_| "?".into()),
                made: self.bytes,
                reason: e.to_string(),
            })?;
            Ok(buf)
        };
        let rgb = at(0, 3 * n)?;
        let depth = at(3 * n, 4 * n)?;
        let semantic = if shared.semantic { at(7 * n, 4 * n)? } else { Vec::new() };
        Ok(OwnedPlanes { rgb, depth, semantic })
    }
}

/// Why a frame could not go through the shared file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SharedFramesError {
    #[error("an observation of {width}×{height} does not fit the shared file of {file_bytes} bytes")]
    DoesNotFit { width: u32, height: u32, file_bytes: u64 },
    #[error("the shared frames file holds {holds} bytes, not the {made} it was made with (did the env truncate it?): {reason}")]
    Truncated { holds: String, made: u64, reason: String },
}

#[cfg(unix)]
fn read_exact_at(f: &std::fs::File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(f, buf, offset)
}

#[cfg(not(unix))]
fn read_exact_at(f: &std::fs::File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    use std::io::{Read, Seek};
    let mut f = f;
    f.seek(std::io::SeekFrom::Start(offset))?;
    f.read_exact(buf)
}

impl FrameFile {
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
        // SAFETY: the env's side (histnav's sim-server): the file is shared by exactly two
        // processes that take turns: the env writes a frame only between a request and its
        // reply, the client reads it (with pread, never mapped) only after the reply and
        // before its next request (the pipe orders them); the client never truncates it.
        let map = unsafe { memmap2::MmapMut::map_mut(file)? };
        Ok(FrameFile { map })
    }

    /// Writes a frame's pixels (the env's side); what the observation says of them.
    pub fn write(&mut self, f: &Frame) -> Result<SharedFrames, SharedFramesError> {
        let n = f.width as usize * f.height as usize;
        if (self.map.len() as u64) < file_bytes(f.width, f.height) {
            return Err(SharedFramesError::DoesNotFit { width: f.width, height: f.height, file_bytes: self.map.len() as u64 });
        }
        self.map[..3 * n].copy_from_slice(&f.rgb);
        self.map[3 * n..7 * n].copy_from_slice(&crate::protocol::pixels::le_bytes(&f.depth));
        if let Some(s) = &f.semantic {
            self.map[7 * n..11 * n].copy_from_slice(&crate::protocol::pixels::le_bytes(s));
        }
        Ok(SharedFrames { semantic: f.semantic.is_some() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frames_file_the_env_shrank_is_a_short_read_not_a_fault() {
        // Was a SIGBUS (exit 135, no message): the client read the pixels out of its own
        // mapping of a file the env had truncated.
        let (reader, path) = FrameReader::create(file_bytes(8, 6)).unwrap();
        let mut env = FrameFile::open(&path, file_bytes(8, 6)).unwrap();
        let f = Frame::new(8, 6, vec![9; 144], vec![1.5; 48], None);
        env.write(&f).unwrap();
        let planes = reader.read(8, 6, SharedFrames { semantic: false }).unwrap();
        assert_eq!((planes.rgb, planes.depth.len()), (vec![9; 144], 192));
        drop(env);
        std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(10).unwrap();
        let e = reader.read(8, 6, SharedFrames { semantic: false }).err().unwrap();
        assert!(matches!(&e, SharedFramesError::Truncated { holds, made: 528, .. } if holds == "10"), "{e}");
        assert!(e.to_string().contains("did the env truncate it?"), "{e}");
        std::fs::remove_file(&path).unwrap();
    }
}
