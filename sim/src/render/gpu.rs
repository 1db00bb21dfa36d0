//! The headless wgpu device: no window, no surface.
//!
//! Takes a real GPU where there is one, else Mesa's software Vulkan (lavapipe) or GL
//! (llvmpipe). `WGPU_BACKEND` (`vulkan`, `gl`, …), `WGPU_ADAPTER_NAME` (a substring of the
//! adapter's name) and `WGPU_POWER_PREF` override the choice, as wgpu documents them.

use std::fmt;

use super::RenderError;

/// One device and its queue, shared by every renderer of a process (creating a lavapipe
/// device takes a noticeable fraction of a second).
pub struct Gpu {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
}

impl fmt::Debug for Gpu {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Gpu")
            .field("adapter", &self.adapter_info())
            .finish()
    }
}

/// What to install when no adapter exists.
const INSTALL_HINT: &str = "no GPU adapter found; on Debian/Ubuntu install Mesa's software \
Vulkan with `apt-get install mesa-vulkan-drivers libvulkan1` (ci/setup.sh does), or set \
WGPU_BACKEND=gl with Mesa's llvmpipe GL installed";

impl Gpu {
    /// Open the best adapter: a discrete or integrated GPU first, a software one otherwise.
    pub fn new() -> Result<Gpu, RenderError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        if adapters.is_empty() {
            return Err(RenderError::NoAdapter(INSTALL_HINT.into()));
        }
        let wanted = std::env::var("WGPU_ADAPTER_NAME")
            .ok()
            .map(|s| s.to_lowercase());
        if let Some(name) = &wanted {
            let all: Vec<String> = adapters
                .iter()
                .map(|a| format!("{} ({:?})", a.get_info().name, a.get_info().backend))
                .collect();
            adapters.retain(|a| a.get_info().name.to_lowercase().contains(name));
            if adapters.is_empty() {
                return Err(RenderError::NoAdapter(format!(
                    "no adapter's name contains WGPU_ADAPTER_NAME={name:?}; available: {}",
                    all.join(", ")
                )));
            }
        }
        // Hardware before software; among equals, Vulkan before GL (lavapipe is faster
        // than llvmpipe GL and exposes more features).
        let rank = |a: &wgpu::Adapter| {
            let i = a.get_info();
            let kind = match i.device_type {
                wgpu::DeviceType::DiscreteGpu => 0,
                wgpu::DeviceType::IntegratedGpu => 1,
                wgpu::DeviceType::VirtualGpu | wgpu::DeviceType::Other => 2,
                wgpu::DeviceType::Cpu => 3,
            };
            let backend = match i.backend {
                wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
                _ => 1,
            };
            (kind, backend)
        };
        adapters.sort_by_key(rank);
        let mut last_err = String::new();
        for adapter in adapters {
            let limits = adapter.limits();
            let desc = wgpu::DeviceDescriptor {
                label: Some("vobench renderer"),
                required_features: wgpu::Features::empty(),
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            };
            match pollster::block_on(adapter.request_device(&desc)) {
                Ok((device, queue)) => {
                    return Ok(Gpu {
                        device,
                        queue,
                        info: adapter.get_info(),
                    });
                }
                Err(e) => {
                    last_err = format!(
                        "{} ({:?}): {e}",
                        adapter.get_info().name,
                        adapter.get_info().backend
                    )
                }
            }
        }
        Err(RenderError::NoAdapter(format!(
            "no adapter gave a device, last: {last_err}; {INSTALL_HINT}"
        )))
    }

    /// Adapter name and backend, e.g. `llvmpipe (LLVM 19.1.7, 256 bits) (Vulkan, Cpu)`: the
    /// `timing.adapter` of `metrics.json`.
    pub fn adapter_info(&self) -> String {
        format!(
            "{} ({:?}, {:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// Whether this is a software rasteriser (lavapipe, llvmpipe, WARP).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }
}
