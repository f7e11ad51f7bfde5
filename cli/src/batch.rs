//! Commands that read many recordings one after another (`classify`, `features`, `eval`,
//! `train`).

/// Keeps memory freed by one recording for the next instead of handing it back to the kernel.
///
/// Each file's buffers (a few hundred kilobytes: the decoded channels, the denoised front
/// microphone, the MFCC's frames) are freed before the next file is read. glibc returns the
/// top of its heap to the kernel once more than `M_TRIM_THRESHOLD` of it is free, so every
/// file then took its buffers as fresh pages again: about 90 page faults a file, a fifth to a
/// quarter of `tapmap classify`'s time over 200 clips. A trim threshold above a file's needs
/// keeps them. Memory is still returned when a process frees more than that at once.
pub fn keep_freed_memory_for_the_next_file() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const TRIM_THRESHOLD_BYTES: i32 = 64 << 20;
        // SAFETY: mallopt only sets a glibc tuning parameter; it has no memory-safety
        // preconditions. Its result (0 when refused) changes nothing but speed.
        let _ = unsafe { nix::libc::mallopt(nix::libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) };
    }
}
