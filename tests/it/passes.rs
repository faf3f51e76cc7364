//! The pass list and the typed plan: what `check --json` says is allocated is what the renderer
//! allocates, per-pass timings follow the plan's passes, and resources retired on a frame slot
//! live until that slot's fence.

use crate::common;
use lampa::gpu::commands::Commands;
use lampa::renderer::Renderer;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `check --json -o output`'s bytes per resource id, buffers and images together.
fn checked_bytes(scene: &Path, output: &str) -> BTreeMap<String, u64> {
    let out = Command::new(env!("CARGO_BIN_EXE_lampa"))
        .args(["check", "--json", "-o", output])
        .arg(scene)
        .output()
        .expect("the lampa binary runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plan: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut bytes = BTreeMap::new();
    for entry in ["buffers", "images"]
        .iter()
        .flat_map(|key| plan[key].as_array().unwrap())
    {
        bytes.insert(
            entry["id"].as_str().unwrap().to_string(),
            entry["bytes"].as_u64().unwrap(),
        );
    }
    bytes
}

fn allocated_bytes(renderer: &Renderer) -> BTreeMap<String, u64> {
    renderer
        .allocated()
        .into_iter()
        .map(|(id, bytes)| {
            let id = serde_json::to_value(id).unwrap();
            (id.as_str().unwrap().to_string(), bytes)
        })
        .collect()
}

#[test]
fn check_json_bytes_equal_what_the_renderer_allocates() {
    let ctx = common::context();
    let dir = tempfile::tempdir().unwrap();
    let room = repo().join("assets/scenes/room.toml");
    // An odd size (rows padded for the readback) without MSAA, and the room as shipped (4x MSAA,
    // so a resolve image; materials shared across vertices, so duplicated vertices).
    let odd = dir.path().join("odd.toml");
    let text = std::fs::read_to_string(&room).unwrap();
    let text = text
        .replace("width = 800", "width = 37")
        .replace("height = 600", "height = 23")
        .replace("samples = 4", "samples = 1")
        .replace(
            "\"../models/",
            &format!("\"{}/assets/models/", repo().display()),
        );
    std::fs::write(&odd, text).unwrap();
    // A PNG's plan has an 8-bit target (issue 10), an EXR's the float one.
    let outputs = [
        ("out.png", lampa::plan::FrameOutput::Png),
        ("out.exr", lampa::plan::FrameOutput::Exr),
    ];
    for (scene_path, (file, output)) in [room, odd]
        .into_iter()
        .flat_map(|p| outputs.map(|o| (p.clone(), o)))
    {
        let scene = lampa::scene::load_scene(&scene_path).unwrap();
        let options = lampa::plan::PlanOptions {
            output,
            ..Default::default()
        };
        let renderer = Renderer::with_options(ctx.clone(), scene, options).unwrap();
        let checked = checked_bytes(&scene_path, file);
        assert_eq!(
            checked,
            allocated_bytes(&renderer),
            "{}",
            scene_path.display()
        );
        assert_eq!(
            checked.values().sum::<u64>(),
            renderer.plan().memory_bytes()
        );
        // The driver may pad an image to its tiles, never give it less.
        let allocated = allocated_bytes(&renderer);
        for (id, memory) in renderer.image_memory() {
            let id = serde_json::to_value(id).unwrap();
            assert!(
                memory >= allocated[id.as_str().unwrap()],
                "{id}: {memory} bytes"
            );
        }
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn timings_follow_the_plan_pass_list() {
    let ctx = common::context();
    let mut scene = lampa::scene::builtin::default_scene().unwrap();
    scene.output.width = 48;
    scene.output.height = 32;
    let mut renderer = Renderer::new(ctx.clone(), scene).unwrap();
    renderer
        .render_sequence(&[0.0, 0.1, 0.2], |_, _| Ok(()))
        .unwrap();
    let names: Vec<String> = renderer
        .plan()
        .passes
        .iter()
        .map(|p| p.name.clone())
        .collect();
    assert_eq!(names, ["raster", "readback"]);
    let timings = renderer.take_timings();
    assert_eq!(timings.len(), 3);
    for t in &timings {
        let got: Vec<&str> = t.passes.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(got, names);
        // Each pair brackets its pass: a positive, finite time (well under the fence time-out).
        assert!(
            t.passes
                .iter()
                .all(|p| p.gpu_ms > 0.0 && p.gpu_ms < 60_000.0),
            "{t:?}"
        );
    }
    drop(renderer);
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn retired_resources_live_until_their_slot_fence() {
    let ctx = common::context();
    let mut commands = Commands::new(&ctx, 2).unwrap();
    let token = Arc::new(());
    let rec = commands.begin(0).unwrap();
    commands.submit(rec).unwrap();
    commands.retire(0, Box::new(token.clone()));
    // Another slot's work does not free it.
    let rec = commands.begin(1).unwrap();
    commands.submit(rec).unwrap();
    assert_eq!(Arc::strong_count(&token), 2);
    // The next begin on slot 0 waits for its fence, then frees what was retired there.
    let rec = commands.begin(0).unwrap();
    assert_eq!(Arc::strong_count(&token), 1);
    commands.submit(rec).unwrap();
    commands.wait_all().unwrap();
    common::assert_no_validation_messages(&ctx);
}

/// A context of its own, since this test provokes validation messages on purpose: they must name
/// the object (and the pass label it was recorded under), not only hex handles. In a process of
/// its own (common::in_a_process_of_its_own says why).
#[test]
fn validation_messages_name_objects_and_passes() {
    if !common::in_a_process_of_its_own("passes::validation_messages_name_objects_and_passes") {
        return;
    }
    use ash::vk;
    let options = lampa::gpu::ContextOptions {
        validation: true,
        device: None,
        ..Default::default()
    };
    let ctx = Arc::new(lampa::gpu::Context::new(&options).unwrap());
    let log = ctx.validation_log().expect("validation is on");
    let buffer = lampa::gpu::Buffer::new(
        &ctx,
        "deliberately misused buffer",
        64,
        vk::BufferUsageFlags::STORAGE_BUFFER,
        gpu_allocator::MemoryLocation::GpuOnly,
    )
    .unwrap();
    let mut commands = Commands::new(&ctx, 1).unwrap();
    let mut rec = commands.begin(0).unwrap();
    rec.begin_label("deliberate pass");
    // SAFETY: a misuse the layer reports at record time (VUID-vkCmdFillBuffer-dstBuffer-00029:
    // the buffer lacks TRANSFER_DST); nothing is submitted, so the device never executes it.
    unsafe { ctx.device().cmd_fill_buffer(rec.raw(), buffer.raw, 0, 4, 0) };
    rec.end_label();
    drop(rec);
    drop(commands);
    drop(buffer);
    let messages = log.messages();
    assert!(!messages.is_empty(), "the misuse was reported");
    assert!(
        messages
            .iter()
            .any(|m| m.contains("deliberately misused buffer")
                && m.contains("pass `deliberate pass`")),
        "{}",
        messages.join("\n")
    );
}

/// Runs build.rs over a shader folder of `files` (path under shaders/, text); returns whether it
/// succeeded, its stderr and the generated shaders.rs (empty on failure).
fn build_shaders(files: &[(&str, &str)]) -> (bool, String, String) {
    let root = tempfile::tempdir().unwrap();
    let shaders = root.path().join("shaders");
    std::fs::create_dir_all(shaders.join("include")).unwrap();
    for (path, text) in files {
        std::fs::write(shaders.join(path), text).unwrap();
    }
    let out_dir = root.path().join("out");
    std::fs::create_dir_all(&out_dir).unwrap();
    let out = Command::new(common::build_script())
        .env("CARGO_MANIFEST_DIR", root.path())
        .env("OUT_DIR", &out_dir)
        .output()
        .unwrap();
    let generated = std::fs::read_to_string(out_dir.join("shaders.rs")).unwrap_or_default();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        generated,
    )
}

const COMPUTE: &str = "#version 460\nlayout(local_size_x = 1) in;\n";

#[test]
fn build_rs_generates_ids_from_the_glsl_and_refuses_two_numbers_for_one_name() {
    let a = format!(
        "{COMPUTE}layout(constant_id = 7) const uint RAY_DEPTH = 2u;\n\
         layout(std430, set = 0, binding = 3) buffer BvhNodes {{ vec4 nodes[]; }};\n\
         layout(set = 0, binding = 4, rgba32f) uniform writeonly image2D colour;\n\
         void main() {{ nodes[0] = vec4(RAY_DEPTH); imageStore(colour, ivec2(0), vec4(0)); }}\n"
    );
    let (ok, err, generated) = build_shaders(&[("a.comp", &a)]);
    assert!(ok, "{err}");
    assert!(
        generated.contains("pub const RAY_DEPTH: u32 = 7;"),
        "{generated}"
    );
    assert!(
        generated.contains("pub const BVH_NODES: u32 = 3;"),
        "{generated}"
    );
    assert!(
        generated.contains("pub const COLOUR: u32 = 4;"),
        "{generated}"
    );

    let b =
        format!("{COMPUTE}layout(constant_id = 8) const uint RAY_DEPTH = 2u;\nvoid main() {{}}\n");
    let (ok, err, _) = build_shaders(&[("a.comp", &a), ("b.comp", &b)]);
    assert!(!ok);
    assert!(
        err.contains("shaders/b.comp:3") && err.contains("RAY_DEPTH") && err.contains("a.comp:3"),
        "{err}"
    );
}
