/// A frame from the first bytes of `data` (zero where `data` ends): every
/// input is a frame, as every bit pattern of one (u32, u32, u64, f64s) is
/// a value.
pub fn frame_of<T: Copy>(data: &[u8]) -> T {
    // SAFETY: all zeros is a value of a plain-numbers frame; at most
    // size_of::<T>() bytes are then written into it.
    unsafe {
        let mut frame: T = std::mem::zeroed();
        let n = data.len().min(std::mem::size_of::<T>());
        std::ptr::copy_nonoverlapping(data.as_ptr(), (&mut frame as *mut T).cast::<u8>(), n);
        frame
    }
}
