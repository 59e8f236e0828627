//! The `ejecta` binary: the command line over the `ejecta` library.

mod cli;

fn main() -> std::process::ExitCode {
    fix_malloc_thresholds();
    cli::main()
}

/// Keeps glibc's malloc from holding freed memory. By default it raises its mmap
/// threshold to the size of each large block freed (up to 32 MiB), so that the blocks
/// of a few MB a run frees at every snapshot and re-sort (a snapshot's row index, a
/// sort's buffers) then come from the heap and stay in the process: a 1e5 quarter-domain
/// run held 420 MiB by 2.0 us that way, against 278 MiB with the threshold fixed at
/// 4 MiB (docs/decisions.md). Blocks below it (a step's pieces of a few hundred KB) are
/// reused from the heap, whose top is trimmed only above 64 MiB free: glibc's default
/// trim of 128 KiB doubles a 1e4 run's system time.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn fix_malloc_thresholds() {
    // SAFETY: mallopt only sets allocator parameters; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 4 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 64 << 20);
    }
}

/// Other allocators keep their own policy.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn fix_malloc_thresholds() {}
