//! Depth and semantic pixels (f32, u32) as the little-endian bytes the protocol carries,
//! in a message and in the shared frames file alike: a view without a copy on a
//! little-endian machine, a conversion elsewhere.

/// A little-endian byte view of f32 or u32 pixels: borrowed on little-endian machines (no
/// copy of a frame), converted elsewhere.
pub fn le_bytes<T: LeBytes>(v: &[T]) -> std::borrow::Cow<'_, [u8]> {
    #[cfg(target_endian = "little")]
    {
        std::borrow::Cow::Borrowed(bytemuck::cast_slice(v))
    }
    #[cfg(not(target_endian = "little"))]
    {
        std::borrow::Cow::Owned(v.iter().flat_map(|x| x.le()).collect())
    }
}

/// f32 or u32 pixels from their little-endian bytes (a whole number of pixels): one copy
/// of the bytes on little-endian machines, converted elsewhere.
pub fn from_le_bytes<T: LeBytes>(bytes: &[u8]) -> Vec<T> {
    const { assert!(std::mem::size_of::<T>() == 4) };
    let n = bytes.len() / 4;
    #[cfg(target_endian = "little")]
    {
        // Not zeroed first: a frame is megabytes, and every byte is written right away.
        let mut v: Vec<T> = Vec::with_capacity(n);
        // SAFETY: T is Pod and 4 bytes wide (f32, u32): any 4·n bytes are n valid values;
        // the capacity holds n of them, all written before the length is set.
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), v.as_mut_ptr().cast::<u8>(), 4 * n);
            v.set_len(n);
        }
        v
    }
    #[cfg(not(target_endian = "little"))]
    {
        bytes.chunks_exact(4).map(|c| T::from_le([c[0], c[1], c[2], c[3]])).collect()
    }
}

/// The pixel types a frame holds besides RGB.
pub trait LeBytes: bytemuck::Pod {
    fn le(self) -> [u8; 4];
    fn from_le(b: [u8; 4]) -> Self;
}
impl LeBytes for f32 {
    fn le(self) -> [u8; 4] {
        self.to_le_bytes()
    }
    fn from_le(b: [u8; 4]) -> Self {
        f32::from_le_bytes(b)
    }
}
impl LeBytes for u32 {
    fn le(self) -> [u8; 4] {
        self.to_le_bytes()
    }
    fn from_le(b: [u8; 4]) -> Self {
        u32::from_le_bytes(b)
    }
}
