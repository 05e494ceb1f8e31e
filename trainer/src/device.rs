//! The device a command runs on, shared by `fit`, its validation and
//! `predict`.

use anyhow::Context as _;
use candle_core::Device;

/// Picks the device: the first CUDA GPU with `--cuda`, else the CPU.
pub fn device(cuda: bool) -> anyhow::Result<Device> {
    if cuda {
        Device::new_cuda(0)
            .context("--cuda: cannot use CUDA device 0 (build kitti-train with --features cuda)")
    } else {
        Ok(Device::Cpu)
    }
}
