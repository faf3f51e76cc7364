//! The Vulkan instance, the optional validation messenger, the chosen device and its allocator.

use super::{vk_err, GpuError, Result};
use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{c_void, CStr};
use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to open the device.
#[derive(Clone, Debug, Default)]
pub struct ContextOptions {
    /// The Khronos validation layer with synchronisation validation, and a messenger that records
    /// every warning and error.
    pub validation: bool,
    /// A device index (as `lampa info` lists them) or a case-insensitive part of its name.
    pub device: Option<String>,
    /// For a window (`lampa view`): the instance extensions its surface needs
    /// (`ash_window::enumerate_required_extensions`). Non-empty also enables `VK_KHR_swapchain`
    /// on the device. Empty (offscreen): no window-system extension is enabled.
    pub surface_extensions: Vec<&'static CStr>,
}

impl ContextOptions {
    /// For tests: the validation layer and synchronisation validation on (opening fails where
    /// the layer is not installed), the first suitable device. Pair it with
    /// [`Context::assert_no_validation_messages`] at the end of each test.
    pub fn for_tests() -> Self {
        ContextOptions {
            validation: true,
            ..ContextOptions::default()
        }
    }

    /// Validation as `LAMPA_VALIDATION=1` asks.
    pub fn from_env() -> Self {
        ContextOptions {
            validation: validation_requested(),
            ..ContextOptions::default()
        }
    }
}

/// Whether `LAMPA_VALIDATION` asks for the validation layer.
pub fn validation_requested() -> bool {
    std::env::var("LAMPA_VALIDATION").is_ok_and(|v| !v.is_empty() && v != "0")
}

/// What `lampa info` prints of one device.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DeviceInfo {
    /// The device's index in the instance's list: what `ContextOptions::device` may name.
    pub index: usize,
    /// The device's name, as the driver reports it.
    pub name: String,
    /// Integrated, discrete, virtual, CPU or other.
    pub kind: String,
    /// The highest Vulkan version the device supports, as `major.minor.patch`.
    pub api_version: String,
    /// The driver's name (VK_KHR_driver_properties).
    pub driver: String,
    /// The driver's version details, free text.
    pub driver_info: String,
    /// The widest and tallest 2D image, in pixels: the largest frame the device renders.
    pub max_image_dimension_2d: u32,
    /// The sample counts a colour attachment may have.
    pub max_color_samples: Vec<u32>,
    /// The largest storage buffer one descriptor may bind, in bytes.
    pub max_storage_buffer_range: u32,
    /// Bytes of push constants a pipeline may use.
    pub max_push_constants_size: u32,
    /// The most invocations one compute work group may have.
    pub max_compute_work_group_invocations: u32,
    /// Total bytes of the device-local memory heaps.
    pub device_local_memory_bytes: u64,
    /// The largest single allocation the device allows (maxMemoryAllocationSize).
    pub max_allocation_bytes: u64,
    /// Nanoseconds per timestamp tick, for turning query results into times.
    pub timestamp_period_ns: f32,
    /// The most invocations a compute subgroup has (maxSubgroupSize).
    pub max_subgroup_size: u32,
    /// Whether a compute pipeline may require full subgroups (computeFullSubgroups, which lampa
    /// enables where the device has it).
    pub full_subgroups: bool,
    /// Whether lampa can use the device: Vulkan 1.3, the features it needs, and a graphics+compute
    /// queue.
    pub suitable: bool,
}

impl DeviceInfo {
    /// Whether the driver cuts an invocation batch's loops short after a fixed number of turns,
    /// all its loops together, which the trace kernels detect and the renderer answers by tracing
    /// again at fewer pixels a lane (the README's Limits): Mesa 22.3's llvmpipe (Debian 12's,
    /// `LP_MAX_TGSI_LOOP_ITERATIONS`, 65,535) does; Mesa 25.0's (bookworm-backports', which CI
    /// runs) does not: its libvulkan_lvp.so no longer names the `looplimiter` value 22.3's does,
    /// and a batch past 65,535 turns there runs to its end. Other drivers do not. `None` for an
    /// llvmpipe between the two, which lampa has not measured (the tests then check the images
    /// only).
    pub fn loop_limiter(&self) -> Option<bool> {
        if !self.driver.contains("llvmpipe") {
            return Some(false);
        }
        let major: u32 = self
            .driver_info
            .split("Mesa ")
            .nth(1)?
            .split('.')
            .next()?
            .parse()
            .ok()?;
        match major {
            ..=22 => Some(true),
            25.. => Some(false),
            _ => None,
        }
    }
}

/// Warnings and errors from the validation layer, kept for the caller to print or count.
#[derive(Default)]
pub struct ValidationLog {
    messages: Mutex<Vec<String>>,
}

impl ValidationLog {
    /// Every message recorded so far, oldest first; empty when validation found nothing.
    pub fn messages(&self) -> Vec<String> {
        self.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

/// One open device. Dropping it tears everything down in the order the layer expects: the
/// allocator before the device, the device before the messenger and instance.
pub struct Context {
    // Private: a caller reaches the queue only through `submit`, which takes its lock, and the
    // allocator only through `Buffer` and `Image`.
    _entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// Object names and command labels, present when validation is on.
    debug_device: Option<ash::ext::debug_utils::Device>,
    /// Shared so the messenger's user-data pointer stays valid for the messenger's life, and so a
    /// test can still read what the layer said while the device and instance were destroyed.
    validation_log: Option<Arc<ValidationLog>>,
    physical_device: vk::PhysicalDevice,
    device: ash::Device,
    queue: vk::Queue,
    /// Vulkan requires host synchronisation of a queue: every submission takes this lock.
    queue_lock: Mutex<()>,
    queue_family: u32,
    info: DeviceInfo,
    limits: vk::PhysicalDeviceLimits,
    allocator: ManuallyDrop<Mutex<Allocator>>,
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // A panic must not unwind into the driver: catch it and carry on.
    let _ = std::panic::catch_unwind(|| {
        if data.is_null() || user.is_null() {
            return;
        }
        // SAFETY: the layer passes a valid callback-data struct for the duration of the call, and
        // `user` is the `ValidationLog` boxed in the `Context` that owns this messenger.
        let (data, log) = unsafe { (&*data, &*(user as *const ValidationLog)) };
        let message = if data.p_message.is_null() {
            String::from("(no message)")
        } else {
            // SAFETY: a non-null p_message is a NUL-terminated string per the spec.
            unsafe { CStr::from_ptr(data.p_message) }
                .to_string_lossy()
                .into_owned()
        };
        // The names of the objects involved and the labels open in the command buffer, so a
        // message says which buffer and which pass, not only hex handles.
        let mut context = Vec::new();
        let name_of = |p: *const std::ffi::c_char| {
            // SAFETY: a non-null name in callback data is a NUL-terminated string for the call.
            (!p.is_null()).then(|| unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
        };
        if !data.p_objects.is_null() {
            // SAFETY: the layer passes `object_count` valid entries at `p_objects`.
            let objects =
                unsafe { std::slice::from_raw_parts(data.p_objects, data.object_count as usize) };
            context.extend(
                objects
                    .iter()
                    .filter_map(|o| name_of(o.p_object_name))
                    .map(|n| format!("object `{n}`")),
            );
        }
        if !data.p_cmd_buf_labels.is_null() {
            // SAFETY: the layer passes `cmd_buf_label_count` valid labels at `p_cmd_buf_labels`.
            let labels = unsafe {
                std::slice::from_raw_parts(data.p_cmd_buf_labels, data.cmd_buf_label_count as usize)
            };
            context.extend(
                labels
                    .iter()
                    .filter_map(|l| name_of(l.p_label_name))
                    .map(|n| format!("pass `{n}`")),
            );
        }
        context.dedup();
        let message = if context.is_empty() {
            message
        } else {
            format!("{message} [{}]", context.join(", "))
        };
        let level = if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
            "error"
        } else {
            "warning"
        };
        let line = format!("validation {level}: {message}");
        eprintln!("{line}");
        if let Ok(mut messages) = log.messages.lock() {
            messages.push(line);
        }
    });
    vk::FALSE
}

fn device_kind_rank(kind: vk::PhysicalDeviceType) -> u32 {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

fn device_kind_name(kind: vk::PhysicalDeviceType) -> &'static str {
    match kind {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
        vk::PhysicalDeviceType::CPU => "CPU",
        _ => "other",
    }
}

fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}

fn sample_counts(flags: vk::SampleCountFlags) -> Vec<u32> {
    [1u32, 2, 4, 8, 16, 32, 64]
        .into_iter()
        .filter(|&n| flags.contains(vk::SampleCountFlags::from_raw(n)))
        .collect()
}

/// The environment variable that names the Vulkan loader library to open instead of the system's
/// `libvulkan.so.1` (a loader installed elsewhere, or a test of the no-loader fault).
pub const LOADER_VAR: &str = "LAMPA_VULKAN_LOADER";

fn load_entry() -> Result<ash::Entry> {
    let entry = match std::env::var_os(LOADER_VAR) {
        // SAFETY: loading a Vulkan loader runs its initialisers; nothing else is touched.
        Some(path) => unsafe { ash::Entry::load_from(&path) }
            .map_err(|e| GpuError::Loader(format!("{e} (named by {LOADER_VAR})"))),
        // SAFETY: as above, for the system's loader.
        None => unsafe { ash::Entry::load() }
            .map_err(|e| GpuError::Loader(format!("libvulkan.so.1: {e}"))),
    }?;
    Ok(entry)
}

fn create_instance(
    entry: &ash::Entry,
    validation: bool,
    surface_extensions: &[&CStr],
) -> Result<ash::Instance> {
    let app = vk::ApplicationInfo::default()
        .application_name(c"lampa")
        .engine_name(c"lampa")
        .api_version(vk::API_VERSION_1_3);
    let mut layers = Vec::new();
    let mut extensions: Vec<_> = surface_extensions.iter().map(|e| e.as_ptr()).collect();
    if validation {
        // SAFETY: plain query of the loader.
        let available = unsafe { entry.enumerate_instance_layer_properties() }
            .map_err(vk_err("vkEnumerateInstanceLayerProperties"))?;
        let present = available
            .iter()
            .any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER));
        if !present {
            return Err(GpuError::NoValidationLayer);
        }
        layers.push(VALIDATION_LAYER.as_ptr());
        extensions.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    let enabled = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
    let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enabled);
    let mut info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&extensions);
    if validation {
        info = info.push_next(&mut features);
    }
    // SAFETY: every pointer in `info` refers to locals that outlive the call.
    unsafe { entry.create_instance(&info, None) }.map_err(|e| match e {
        vk::Result::ERROR_INCOMPATIBLE_DRIVER => GpuError::NoDevice,
        e => GpuError::from_vk("vkCreateInstance", e),
    })
}

fn describe(
    instance: &ash::Instance,
    index: usize,
    physical: vk::PhysicalDevice,
) -> (DeviceInfo, vk::PhysicalDeviceLimits, Option<u32>) {
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut maintenance3 = vk::PhysicalDeviceMaintenance3Properties::default();
    let mut subgroup_size = vk::PhysicalDeviceSubgroupSizeControlProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default()
        .push_next(&mut driver)
        .push_next(&mut maintenance3)
        .push_next(&mut subgroup_size);
    // SAFETY: `physical` was enumerated from `instance`; the out-structs are valid.
    unsafe { instance.get_physical_device_properties2(physical, &mut props2) };
    let props = props2.properties;
    let mut f13 = vk::PhysicalDeviceVulkan13Features::default();
    let mut features2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f13);
    // SAFETY: as above.
    unsafe { instance.get_physical_device_features2(physical, &mut features2) };
    let write_without_format = features2.features.shader_storage_image_write_without_format;
    let has_features = f13.dynamic_rendering == vk::TRUE
        && f13.synchronization2 == vk::TRUE
        && f13.maintenance4 == vk::TRUE
        && write_without_format == vk::TRUE;
    // SAFETY: as above.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
    let family = families.iter().position(|f| {
        f.queue_flags
            .contains(vk::QueueFlags::GRAPHICS | vk::QueueFlags::COMPUTE)
            && f.timestamp_valid_bits > 0
    });
    // SAFETY: as above.
    let memory = unsafe { instance.get_physical_device_memory_properties(physical) };
    let device_local: u64 = memory.memory_heaps[..memory.memory_heap_count as usize]
        .iter()
        .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .sum();
    let name = props
        .device_name_as_c_str()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let limits = props.limits;
    let info = DeviceInfo {
        index,
        name,
        kind: device_kind_name(props.device_type).to_string(),
        api_version: version_string(props.api_version),
        driver: driver
            .driver_name_as_c_str()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        driver_info: driver
            .driver_info_as_c_str()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default(),
        max_image_dimension_2d: limits.max_image_dimension2_d,
        max_color_samples: sample_counts(
            limits.framebuffer_color_sample_counts & limits.framebuffer_depth_sample_counts,
        ),
        max_storage_buffer_range: limits.max_storage_buffer_range,
        max_push_constants_size: limits.max_push_constants_size,
        max_compute_work_group_invocations: limits.max_compute_work_group_invocations,
        device_local_memory_bytes: device_local,
        max_allocation_bytes: maintenance3.max_memory_allocation_size,
        timestamp_period_ns: limits.timestamp_period,
        max_subgroup_size: subgroup_size.max_subgroup_size,
        full_subgroups: f13.subgroup_size_control == vk::TRUE
            && f13.compute_full_subgroups == vk::TRUE,
        suitable: props.api_version >= vk::API_VERSION_1_3 && has_features && family.is_some(),
    };
    (info, limits, family.map(|f| f as u32))
}

/// Every Vulkan device the loader sees, for `lampa info`. Opens an instance without a device.
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry()?;
    let instance = create_instance(&entry, false, &[])?;
    // SAFETY: a valid instance; it is destroyed below whatever the result.
    let devices = unsafe { instance.enumerate_physical_devices() }
        .map_err(vk_err("vkEnumeratePhysicalDevices"));
    let infos = devices.map(|devices| {
        devices
            .iter()
            .enumerate()
            .map(|(i, &d)| describe(&instance, i, d).0)
            .collect()
    });
    // SAFETY: nothing created from the instance remains.
    unsafe { instance.destroy_instance(None) };
    infos
}

/// Raises glibc's thresholds for handing freed heap memory back to the kernel, once per process,
/// when the device is a CPU one. lavapipe's rasteriser threads allocate and free their binning
/// memory every frame, and glibc returned each thread heap's free top to the kernel (madvise)
/// once more than 128 KiB of it was free, so every frame faulted those pages back in and cleared
/// them: a quarter of a raster frame's samples were in the kernel's page-fault and page-clearing
/// code (`perf` over `lampa bench tests/bench/eight_lights.toml --shading vertex`), and with the
/// thresholds raised that frame's raster pass went from 26-32 ms to 15-21 ms. The cost is up to
/// 64 MiB of freed memory a heap keeps for reuse. It changes the whole process's allocator,
/// which is what a program using lampa on lavapipe wants; elsewhere nothing is changed.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only sets allocator parameters; these two take any positive size.
            // A refusal (0) leaves glibc's defaults, which are correct, only slower.
            unsafe {
                libc::mallopt(libc::M_TRIM_THRESHOLD, 64 << 20);
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            }
        });
    }
}

impl Context {
    /// Opens the device `options` choose (the first suitable one by kind if none is named), with
    /// validation if asked for.
    pub fn new(options: &ContextOptions) -> Result<Context> {
        let entry = load_entry()?;
        let instance = create_instance(&entry, options.validation, &options.surface_extensions)?;
        // From here on a failure must destroy what was made: `Partial` does it on drop.
        let mut partial = Partial {
            instance: Some(instance),
            debug: None,
        };
        let instance = partial.instance.as_ref().expect("just set");

        let mut validation_log = None;
        if options.validation {
            let log = Arc::new(ValidationLog::default());
            let debug_utils = ash::ext::debug_utils::Instance::new(&entry, instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                        | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(debug_callback))
                .user_data(Arc::as_ptr(&log) as *mut c_void);
            // SAFETY: the callback and the boxed log outlive the messenger (destroyed in Drop).
            let messenger = unsafe { debug_utils.create_debug_utils_messenger(&info, None) }
                .map_err(vk_err("vkCreateDebugUtilsMessengerEXT"))?;
            partial.debug = Some((debug_utils, messenger));
            validation_log = Some(log);
        }

        // SAFETY: a valid instance.
        let physicals = unsafe { instance.enumerate_physical_devices() }
            .map_err(vk_err("vkEnumeratePhysicalDevices"))?;
        let described: Vec<_> = physicals
            .iter()
            .enumerate()
            .map(|(i, &d)| (d, describe(instance, i, d)))
            .collect();
        let chosen = match &options.device {
            Some(wanted) => {
                let lower = wanted.to_lowercase();
                let found = described.iter().find(|(_, (info, _, _))| {
                    wanted.parse::<usize>().ok() == Some(info.index)
                        || info.name.to_lowercase().contains(&lower)
                });
                match found {
                    Some(found) => found,
                    None => {
                        let available = described
                            .iter()
                            .map(|(_, (i, _, _))| format!("{}: {}", i.index, i.name))
                            .collect::<Vec<_>>()
                            .join(", ");
                        return Err(GpuError::UnknownDevice {
                            wanted: wanted.clone(),
                            available,
                        });
                    }
                }
            }
            None => described
                .iter()
                .filter(|(_, (info, _, _))| info.suitable)
                .min_by_key(|(d, _)| {
                    // SAFETY: enumerated from this instance.
                    let props = unsafe { instance.get_physical_device_properties(*d) };
                    device_kind_rank(props.device_type)
                })
                .ok_or(GpuError::NoDevice)?,
        };
        let (physical_device, (info, limits, family)) = chosen.clone();
        if !info.suitable {
            return Err(GpuError::MissingFeature {
                device: info.name.clone(),
                feature: "Vulkan 1.3 with dynamicRendering, synchronization2, maintenance4, \
                          shaderStorageImageWriteWithoutFormat and a graphics+compute queue with \
                          timestamps"
                    .to_string(),
            });
        }
        let queue_family = family.expect("suitable implies a queue family");
        if info.kind == device_kind_name(vk::PhysicalDeviceType::CPU) {
            keep_freed_memory();
        }

        let priorities = [1.0f32];
        let queues = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family)
            .queue_priorities(&priorities)];
        // maintenance4: glslang's SPIR-V 1.6 uses LocalSizeId for compute shaders, which needs it.
        // computeFullSubgroups (with subgroupSizeControl, which it belongs to): the trace
        // kernels that take their work by subgroups need them full (src/passes/trace.rs).
        let mut f13 = vk::PhysicalDeviceVulkan13Features::default()
            .dynamic_rendering(true)
            .synchronization2(true)
            .maintenance4(true)
            .subgroup_size_control(info.full_subgroups)
            .compute_full_subgroups(info.full_subgroups);
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default().host_query_reset(true);
        // shaderStorageImageWriteWithoutFormat: the raytrace kernel writes a float or an 8-bit
        // colour target (shaders/include/trace_kernel.glsl).
        let features =
            vk::PhysicalDeviceFeatures::default().shader_storage_image_write_without_format(true);
        let mut features2 = vk::PhysicalDeviceFeatures2::default()
            .features(features)
            .push_next(&mut f12)
            .push_next(&mut f13);
        // Only a window's context presents: offscreen contexts stay free of WSI extensions.
        let device_extensions = if options.surface_extensions.is_empty() {
            vec![]
        } else {
            vec![ash::khr::swapchain::NAME.as_ptr()]
        };
        let device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&device_extensions)
            .push_next(&mut features2);
        // SAFETY: the physical device belongs to the instance; all pointers are to locals.
        let device = unsafe { instance.create_device(physical_device, &device_info, None) }
            .map_err(vk_err("vkCreateDevice"))?;
        // SAFETY: the family and index exist: we asked for exactly one queue of it.
        let queue = unsafe { device.get_device_queue(queue_family, 0) };

        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: nothing was created from the device yet.
                unsafe { device.destroy_device(None) };
                return Err(GpuError::Allocation {
                    what: "the allocator".into(),
                    message: e.to_string(),
                });
            }
        };
        let instance = partial.instance.take().expect("set above");
        let debug = partial.debug.take();
        let debug_device = debug
            .as_ref()
            .map(|_| ash::ext::debug_utils::Device::new(&instance, &device));
        Ok(Context {
            _entry: entry,
            instance,
            debug,
            debug_device,
            validation_log,
            physical_device,
            device,
            queue,
            queue_lock: Mutex::new(()),
            queue_family,
            info,
            limits,
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
        })
    }

    /// The Vulkan entry points, for extension loaders that need them (surfaces).
    pub fn entry(&self) -> &ash::Entry {
        &self._entry
    }

    /// Presents on the one queue, holding its lock as [`Context::submit`] does. Returns whether
    /// the swapchain is suboptimal; `ERROR_OUT_OF_DATE_KHR` comes back as the error it is, for
    /// the caller to recreate the swapchain.
    pub fn present(
        &self,
        loader: &ash::khr::swapchain::Device,
        info: &vk::PresentInfoKHR<'_>,
    ) -> std::result::Result<bool, vk::Result> {
        let _queue = self.queue_lock.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the queue belongs to this device and is held exclusively under the lock; the
        // caller passes a swapchain of this device and semaphores its submission signals.
        unsafe { loader.queue_present(self.queue, info) }
    }

    /// The Vulkan instance, for extension loaders.
    pub fn instance(&self) -> &ash::Instance {
        &self.instance
    }

    /// The physical device in use, for queries of its properties and formats.
    pub fn physical_device(&self) -> vk::PhysicalDevice {
        self.physical_device
    }

    /// The logical device, for creating objects and recording commands; submissions go through
    /// [`Context::submit`].
    pub fn device(&self) -> &ash::Device {
        &self.device
    }

    /// The queue family every submission goes to (graphics and compute).
    pub fn queue_family(&self) -> u32 {
        self.queue_family
    }

    /// What `lampa info` reports of this device.
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// The device's limits, for checking a plan (image size, samples, buffer ranges) before
    /// building.
    pub fn limits(&self) -> &vk::PhysicalDeviceLimits {
        &self.limits
    }

    pub(crate) fn allocator(&self) -> &Mutex<Allocator> {
        &self.allocator
    }

    /// The debug-utils device functions, when validation is on.
    pub fn debug_utils(&self) -> Option<&ash::ext::debug_utils::Device> {
        self.debug_device.as_ref()
    }

    /// Submits to the one queue, holding its lock (Vulkan requires queue access to be externally
    /// synchronised).
    pub fn submit(&self, submits: &[vk::SubmitInfo2<'_>], fence: vk::Fence) -> Result<()> {
        let _queue = self.queue_lock.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: the queue belongs to this device and is held exclusively under the lock; the
        // caller hands over command buffers that are executable and a fence that is unsignalled.
        unsafe { self.device.queue_submit2(self.queue, submits, fence) }
            .map_err(vk_err("vkQueueSubmit2"))
    }

    /// Names `handle` for validation messages (a no-op without validation).
    pub fn name_object<H: vk::Handle>(&self, handle: H, name: &str) {
        if let Some(utils) = &self.debug_device {
            let Ok(name) = std::ffi::CString::new(name) else {
                return;
            };
            let info = vk::DebugUtilsObjectNameInfoEXT::default()
                .object_handle(handle)
                .object_name(&name);
            // SAFETY: `handle` is a live object of this device; the name lives through the call.
            // Naming only affects messages, so a failure is not worth an error.
            let _ = unsafe { utils.set_debug_utils_object_name(&info) };
        }
    }

    /// Every validation warning and error so far (empty without validation).
    pub fn validation_messages(&self) -> Vec<String> {
        self.validation_log
            .as_ref()
            .map(|l| l.messages())
            .unwrap_or_default()
    }

    /// The log itself, which outlives the context: messages from teardown (leaked objects) land
    /// in it too.
    pub fn validation_log(&self) -> Option<Arc<ValidationLog>> {
        self.validation_log.clone()
    }

    /// Panics, listing them, if the validation layer has reported anything so far, or if
    /// validation is off (a test would then pass without having been checked).
    #[track_caller]
    pub fn assert_no_validation_messages(&self) {
        assert!(
            self.validation_enabled(),
            "validation is off: open the context with ContextOptions::for_tests()"
        );
        let messages = self.validation_messages();
        assert!(
            messages.is_empty(),
            "{} validation message(s):\n{}",
            messages.len(),
            messages.join("\n")
        );
    }

    /// Whether the validation layer is on and its messages recorded.
    pub fn validation_enabled(&self) -> bool {
        self.validation_log.is_some()
    }

    /// Waits until the device is idle, so resources can be destroyed.
    pub fn wait_idle(&self) -> Result<()> {
        // vkDeviceWaitIdle needs every queue externally synchronised, hence the lock.
        let _queue = self.queue_lock.lock().unwrap_or_else(|p| p.into_inner());
        // SAFETY: a valid device.
        unsafe { self.device.device_wait_idle() }.map_err(vk_err("vkDeviceWaitIdle"))
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // SAFETY: drop order matters to the layer: every resource of ours is gone by now (they
        // borrow the context), the allocator frees its blocks before the device goes, then the
        // device, the messenger and the instance.
        unsafe {
            let _ = self.device.device_wait_idle();
            ManuallyDrop::drop(&mut self.allocator);
            self.device.destroy_device(None);
            if let Some((utils, messenger)) = self.debug.take() {
                utils.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// Cleans up the instance (and messenger) if `Context::new` fails halfway.
struct Partial {
    instance: Option<ash::Instance>,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
}

impl Drop for Partial {
    fn drop(&mut self) {
        // SAFETY: only reached with objects `Context::new` created and did not hand over.
        unsafe {
            if let Some((utils, messenger)) = self.debug.take() {
                utils.destroy_debug_utils_messenger(messenger, None);
            }
            if let Some(instance) = self.instance.take() {
                instance.destroy_instance(None);
            }
        }
    }
}
