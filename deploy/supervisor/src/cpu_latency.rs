//! A PM QoS request on the CPUs' wake-up latency (`/dev/cpu_dma_latency`, the kernel's
//! `pm_qos` interface): while the request is held, idle CPUs may only enter idle states whose
//! exit latency is at most the requested number of microseconds. 0 keeps idle CPUs polling
//! instead of halting. In a VM with the haltpoll idle driver and halt polling off (this
//! project's CI machine), every wake-up of a sleeping process otherwise goes through a halted
//! vCPU, ~40 µs; a lockstep tick has four such hops. Real-time robot stacks hold this request
//! for the same reason; it costs power (idle CPUs spin), so it is opt-in.
//!
//! The kernel drops the request when the file is closed, also when the process dies: nothing
//! outlives the run.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The kernel's PM QoS device for the CPU wake-up latency.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Largest request accepted: a second (the kernel takes an `i32` of microseconds).
pub const MAX_LATENCY_US: u32 = 1_000_000;

/// Why a request could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CpuLatencyError {
    /// The value is out of range.
    #[error("a CPU wake-up latency of {0} µs is out of range (0..={MAX_LATENCY_US})")]
    OutOfRange(u32),
    /// The device could not be opened or written (typically: not root).
    #[error(
        "cannot request a CPU wake-up latency of {latency_us} µs through {path}: {source} \
         (the device is writable by root only; run without the option, or as root)"
    )]
    Device { latency_us: u32, path: PathBuf, source: std::io::Error },
}

/// A held request; dropping it releases the request.
#[derive(Debug)]
pub struct CpuLatencyRequest {
    latency_us: u32,
    _device: std::fs::File,
}

impl CpuLatencyRequest {
    /// Requests at most `latency_us` µs of CPU wake-up latency through [`CPU_DMA_LATENCY`].
    pub fn hold(latency_us: u32) -> Result<Self, CpuLatencyError> {
        Self::hold_at(Path::new(CPU_DMA_LATENCY), latency_us)
    }

    /// Like [`Self::hold`], through the device at `path` (tests use a plain file).
    pub fn hold_at(path: &Path, latency_us: u32) -> Result<Self, CpuLatencyError> {
        if latency_us > MAX_LATENCY_US {
            return Err(CpuLatencyError::OutOfRange(latency_us));
        }
        let device_error = |source| CpuLatencyError::Device { latency_us, path: path.to_path_buf(), source };
        let mut device = std::fs::OpenOptions::new().write(true).open(path).map_err(device_error)?;
        // The device takes the value as a binary s32 in native byte order (kernel
        // Documentation/power/pm_qos_interface.rst).
        device.write_all(&(latency_us as i32).to_ne_bytes()).map_err(device_error)?;
        Ok(Self { latency_us, _device: device })
    }

    /// The requested latency.
    pub fn latency_us(&self) -> u32 {
        self.latency_us
    }
}

/// Holds a request if `latency_us` is given.
pub fn hold_if_requested(latency_us: Option<u32>) -> Result<Option<CpuLatencyRequest>, CpuLatencyError> {
    latency_us.map(CpuLatencyRequest::hold).transpose()
}

/// The command-line option of `resmon run` and the benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::Args)]
pub struct CpuLatencyArg {
    /// Hold a PM QoS request for at most this CPU wake-up latency (µs) while running, through
    /// /dev/cpu_dma_latency (root only). 0 keeps idle CPUs polling instead of halting: waking a
    /// sleeping process gets much cheaper, at the cost of power.
    #[arg(long, value_name = "MICROSECONDS")]
    pub cpu_latency_us: Option<u32>,
}

impl CpuLatencyArg {
    /// The option among a harness-less `cargo bench` target's arguments
    /// (`-- --cpu-latency-us N`), which cargo mixes with its own (`--bench`).
    pub fn from_bench_args(args: &[String]) -> Result<Self, String> {
        let Some(at) = args.iter().position(|a| a == "--cpu-latency-us") else {
            return Ok(Self::default());
        };
        let value = args.get(at + 1).ok_or("--cpu-latency-us needs a value in microseconds")?;
        let us = value.parse::<u32>().map_err(|e| format!("--cpu-latency-us {value:?}: {e}"))?;
        Ok(Self { cpu_latency_us: Some(us) })
    }

    /// Holds the request, if one was asked for.
    pub fn hold(&self) -> Result<Option<CpuLatencyRequest>, CpuLatencyError> {
        hold_if_requested(self.cpu_latency_us)
    }
}

/// How a run's table names the CPU idle policy it ran under.
pub fn describe(request: Option<&CpuLatencyRequest>) -> String {
    match request {
        Some(r) => format!("CPU wake-up latency held at ≤ {} µs ({CPU_DMA_LATENCY})", r.latency_us()),
        None => "CPU wake-up latency: the kernel's default idle policy (no PM QoS request)".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_writes_the_latency_as_a_native_s32() {
        let dir = std::env::temp_dir().join(format!("resmon-cpu-latency-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("device");
        std::fs::write(&path, b"").unwrap();
        let request = CpuLatencyRequest::hold_at(&path, 7).expect("held");
        assert_eq!(request.latency_us(), 7);
        assert_eq!(std::fs::read(&path).unwrap(), 7i32.to_ne_bytes());
        assert!(describe(Some(&request)).contains("≤ 7 µs"));
        drop(request);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_bench_targets_find_the_option_among_cargos_arguments() {
        let args = |list: &[&str]| list.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(CpuLatencyArg::from_bench_args(&args(&["ipc", "--bench", "--quick"])), Ok(CpuLatencyArg::default()));
        assert_eq!(CpuLatencyArg::from_bench_args(&args(&["ipc", "--bench", "--cpu-latency-us", "0"])), Ok(CpuLatencyArg { cpu_latency_us: Some(0) }));
        let err = CpuLatencyArg::from_bench_args(&args(&["ipc", "--cpu-latency-us"])).unwrap_err();
        assert!(err.contains("needs a value"), "{err}");
        let err = CpuLatencyArg::from_bench_args(&args(&["ipc", "--cpu-latency-us", "-3"])).unwrap_err();
        assert!(err.contains("\"-3\""), "{err}");
    }

    #[test]
    fn a_missing_device_or_a_huge_value_is_a_clear_error() {
        let missing = Path::new("/nonexistent-resmon-dir/cpu_dma_latency");
        let err = CpuLatencyRequest::hold_at(missing, 0).unwrap_err().to_string();
        assert!(err.contains("/nonexistent-resmon-dir/cpu_dma_latency") && err.contains("0 µs") && err.contains("root"), "{err}");
        let err = CpuLatencyRequest::hold_at(missing, MAX_LATENCY_US + 1).unwrap_err().to_string();
        assert!(err.contains("out of range"), "{err}");
        assert!(describe(None).contains("default idle policy"));
        assert!(hold_if_requested(None).expect("nothing to hold").is_none());
    }
}
