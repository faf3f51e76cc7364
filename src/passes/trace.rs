//! The trace pass of raytrace mode: `shaders/trace/trace.comp` (`trace_list.comp` for a scene
//! without a tree) casts each pixel's primary rays (the output's samples, at the raster pass's
//! sub-pixel positions), runs the seed's Trace over the BVH and writes the mean into the colour
//! target as a storage image. It counts the rays it casts by kind into the slot's ray-count
//! buffer, which it zeroes first. Hybrid mode's trace pass (`shaders/trace/hybrid.comp`, each
//! pixel's G-buffer hit as its first ray's) is built here too.
//!
//! Reads: lights, materials, the BVH's three buffers, the trace camera, the push constants (the
//! frame, the stride of the order its rows of workgroups are taken in: `row_stride`, and the grid
//! that work taken from a counter is cut from). Writes: the colour target (GENERAL layout), the
//! ray counts and the work counters. The barriers around it follow from the plan's declared uses;
//! inside, it orders its own fills of the counters before the dispatch.

use crate::gpu::commands::Recording;
use crate::gpu::compute::{Binding, ComputeDesc, ComputePipeline};
use crate::gpu::pipeline::SpecConstants;
use crate::gpu::types::{GpuFrame, GpuTraceCamera};
use crate::gpu::{Context, Result};
use crate::passes::{FrameInput, Pass, Resources};
use crate::plan::{PassKind, PassPlan, Plan, ResourceId};
use crate::shaders::binding;
use ash::vk;
use glam::{DVec3, Vec4};
use std::sync::Arc;

/// The kernels' workgroups cover 8 x 8 pixels per item of a lane: 64 invocations (trace.comp's
/// and hybrid.comp's local size, 64 x 1), each taking `TRACE_ITEMS_PER_LANE` pixels of its
/// batch's region of the workgroup's band (trace.glsl's trace_item_pixel), so a workgroup spans
/// 8 x `TRACE_ITEMS_PER_LANE` columns and 8 rows.
const TILE: u32 = 8;

/// The compute pass that ray-traces reflections, refractions and shadows over the BVH.
pub struct TracePass {
    ctx: Arc<Context>,
    compute: ComputePipeline,
    extent: (u32, u32),
    /// The pixels each invocation takes (the pass's `TRACE_ITEMS_PER_LANE`).
    items_per_lane: u32,
    /// Each dispatch's lights, first and end: one dispatch of every light but where the plan
    /// shares them out (its `LIGHT_GROUPS`, trace.glsl's notes).
    light_groups: Vec<(u32, u32)>,
    /// Whether the kernel's subgroups take their work from the dispatch's counter (the plan's
    /// `TRACE_SHARED_WORK`), which needs them full.
    shared_work: bool,
    /// What its descriptor sets point at.
    bindings: Bindings,
}

/// The resources a trace pass's descriptor sets point at, by binding.
struct Bindings {
    buffers: Vec<(u32, ResourceId)>,
    images: Vec<(u32, ResourceId)>,
    texels: Vec<(u32, ResourceId)>,
    /// With the bytes bound of each (from its start).
    uniforms: Vec<(u32, ResourceId, u64)>,
}

impl Bindings {
    /// Writes every binding of every frame slot's set.
    fn bind(&self, compute: &mut ComputePipeline, resources: &Resources) -> Result<()> {
        for slot in 0..crate::plan::FRAME_SLOTS as usize {
            for &(b, id) in &self.buffers {
                compute.bind_buffer(slot, b, resources.buffer(id, slot));
            }
            for &(b, id) in &self.images {
                compute.bind_storage_image(slot, b, resources.image(id));
            }
            for &(b, id) in &self.texels {
                compute.bind_texel_buffer(slot, b, resources.buffer(id, slot))?;
            }
            for &(b, id, range) in &self.uniforms {
                compute.bind_uniform_buffer(slot, b, resources.buffer(id, slot), range);
            }
        }
        Ok(())
    }
}

impl TracePass {
    /// Builds the compute pipeline and descriptor sets for `plan`'s trace pass.
    pub fn new(
        ctx: &Arc<Context>,
        plan: &Plan,
        pass: &PassPlan,
        resources: &Resources,
    ) -> Result<TracePass> {
        let spec = pass
            .specialisation
            .iter()
            .fold(SpecConstants::default(), |spec, c| {
                spec.u32(c.id, &c.name, c.value)
            });
        let slots = crate::plan::FRAME_SLOTS as usize;
        let hybrid = pass.kind == PassKind::HybridTrace;
        let buffers = vec![
            (binding::LIGHTS_STORAGE, ResourceId::Lights),
            (binding::TRACE_RAYS, ResourceId::RayCounts),
            (binding::TRACE_WORK, ResourceId::TraceWork),
        ];
        // The target twice: written at one binding, read at the other (colour_before.glsl says
        // why); a kernel that only writes leaves the second unused.
        let mut images = vec![
            (binding::COLOUR_TARGET, ResourceId::Colour),
            (binding::COLOUR_BEFORE, ResourceId::Colour),
        ];
        if hybrid {
            images.push((binding::GBUFFER_HIT, ResourceId::GBufferHit));
            images.push((binding::GBUFFER_NORMALS, ResourceId::GBufferNormals));
        }
        // What the kernels read at a per-lane index inside branches and loops, as texels
        // (bindings.glsl's LAMPA_MATERIALS_AS_TEXELS says why).
        let texels = [
            (binding::BVH_NODES, ResourceId::BvhNodes),
            (binding::BVH_PRIMITIVES, ResourceId::BvhPrimitives),
            (binding::BVH_NORMALS, ResourceId::BvhNormals),
            (binding::MATERIAL_TEXELS, ResourceId::Materials),
        ];
        // The lights as far as a uniform buffer reaches (the kernel reads them there only where
        // they all fit, see the plan's LIGHTS_UNIFORM); of the primitives, the list's records at
        // most (bvh.glsl's BvhList); raytrace's camera.
        let mut uniforms = vec![
            (
                binding::LIGHTS,
                ResourceId::Lights,
                u64::from(ctx.limits().max_uniform_buffer_range),
            ),
            (
                binding::BVH_LIST,
                ResourceId::BvhPrimitives,
                (crate::bvh::LIST_LIMIT * std::mem::size_of::<crate::bvh::GpuPrimitive>()) as u64,
            ),
            (
                binding::BVH_ROOT,
                ResourceId::BvhRoot,
                std::mem::size_of::<crate::bvh::GpuRootBox>() as u64,
            ),
        ];
        if !hybrid {
            uniforms.push((
                binding::TRACE_CAMERA,
                ResourceId::TraceCamera,
                std::mem::size_of::<crate::gpu::types::GpuTraceCamera>() as u64,
            ));
        }
        let count = buffers
            .iter()
            .chain(&images)
            .chain(&texels)
            .map(|b| b.0)
            .chain(uniforms.iter().map(|u| u.0))
            .max()
            .unwrap_or(0)
            + 1;
        let mut bindings = vec![Binding::StorageBuffer; count as usize];
        for &(b, _) in &images {
            bindings[b as usize] = Binding::StorageImage;
        }
        for &(b, _) in &texels {
            bindings[b as usize] = Binding::TexelBuffer;
        }
        for &(b, _, _) in &uniforms {
            bindings[b as usize] = Binding::UniformBuffer;
        }
        let shared_work = pass
            .constant(crate::shaders::spec_id::TRACE_SHARED_WORK)
            .is_some_and(|v| v != 0);
        let defines: Vec<&str> = pass.defines.iter().map(String::as_str).collect();
        // build.rs makes every subset of a kernel's variants (a test holds it to that); the
        // kernel with everything in renders the same image, only its pipeline builds slower.
        let code = if pass.pipeline == crate::plan::TRACE_GROUPED_KERNEL {
            crate::shaders::TRACE_TRACE_GROUPED_COMP
        } else {
            crate::shaders::variant(&pass.pipeline, &defines)
                .or_else(|| crate::shaders::variant(&pass.pipeline, &[]))
                .unwrap_or(if hybrid {
                    crate::shaders::TRACE_HYBRID_COMP
                } else {
                    crate::shaders::TRACE_TRACE_COMP
                })
        };
        let mut compute = ComputePipeline::new(
            ctx,
            &ComputeDesc {
                name: if hybrid { "hybrid trace" } else { "trace" },
                code,
                spec: &spec,
                bindings: &bindings,
                push_constant_bytes: PUSH_BYTES as u32,
                sets: slots,
                // A unit is one subgroup's lanes (trace.glsl's trace_take_unit): a partial
                // subgroup would leave pixels untraced.
                full_subgroups: shared_work,
            },
        )?;
        let bindings = Bindings {
            buffers,
            images,
            texels: texels.to_vec(),
            uniforms,
        };
        bindings.bind(&mut compute, resources)?;
        let constant = |id| pass.constant(id);
        let items_per_lane =
            constant(crate::shaders::spec_id::TRACE_ITEMS_PER_LANE).map_or(1, |n| n.max(1));
        let lights = constant(crate::shaders::spec_id::LIGHT_COUNT).unwrap_or(0);
        let groups = constant(crate::shaders::spec_id::LIGHT_GROUPS)
            .map_or(1, |n| n.clamp(1, lights.max(1)));
        let light_groups = light_group_ranges(lights, groups);
        Ok(TracePass {
            ctx: ctx.clone(),
            compute,
            extent: (plan.width, plan.height),
            items_per_lane,
            light_groups,
            shared_work,
            bindings,
        })
    }
}

impl Pass for TracePass {
    fn rebind(
        &mut self,
        plan: &Plan,
        resources: &Resources,
        _draws: &[crate::plan::Draw],
    ) -> Result<()> {
        self.extent = (plan.width, plan.height);
        self.compute.release_views();
        self.bindings.bind(&mut self.compute, resources)
    }

    fn record(&self, rec: &mut Recording, resources: &Resources, input: &FrameInput<'_>) {
        let slot = rec.slot();
        let zeroed = [ResourceId::RayCounts, ResourceId::TraceWork].map(|id| {
            let buffer = resources.buffer(id, slot);
            // SAFETY: the command buffer is recording; the buffer lives in `resources`, which
            // the renderer keeps until the slot's fence, and was created with TRANSFER_DST (the
            // plan declares the fill as a transfer write).
            unsafe {
                self.ctx
                    .device()
                    .cmd_fill_buffer(rec.raw(), buffer.raw, 0, vk::WHOLE_SIZE, 0);
            }
            vk::BufferMemoryBarrier2::default()
                // vkCmdFillBuffer runs in the COPY stage (synchronisation validation reports it
                // there).
                .src_stage_mask(vk::PipelineStageFlags2::ALL_TRANSFER)
                .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
                .dst_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
                .dst_access_mask(
                    vk::AccessFlags2::SHADER_STORAGE_READ | vk::AccessFlags2::SHADER_STORAGE_WRITE,
                )
                .buffer(buffer.raw)
                .offset(0)
                .size(vk::WHOLE_SIZE)
        });
        rec.barrier(&vk::DependencyInfo::default().buffer_memory_barriers(&zeroed));
        let groups = [
            self.extent.0.div_ceil(TILE * self.items_per_lane),
            self.extent.1.div_ceil(TILE),
            1,
        ];
        // Work from a counter: a few workgroups, whose first subgroups take every unit
        // (shared_work_groups); else the grid.
        let dispatched = if self.shared_work {
            [shared_work_groups(groups[0] * groups[1]), 1, 1]
        } else {
            groups
        };
        let mut push = [0u8; PUSH_BYTES];
        let frame = bytemuck::bytes_of(input.frame);
        push[..frame.len()].copy_from_slice(frame);
        let f = frame.len();
        push[f..f + 4].copy_from_slice(&row_stride(groups[1]).to_ne_bytes());
        push[f + 4..f + 8].copy_from_slice(&LOOP_CHECK_TURNS.to_ne_bytes());
        push[f + 16..f + 20].copy_from_slice(&(groups[0] | groups[1] << 16).to_ne_bytes());
        for (i, &(first, end)) in self.light_groups.iter().enumerate() {
            if i > 0 {
                // Each group adds to the colours the one before stored, and counts into the same
                // counters.
                let added = [vk::MemoryBarrier2::default()
                    .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
                    .src_access_mask(vk::AccessFlags2::SHADER_STORAGE_WRITE)
                    .dst_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
                    .dst_access_mask(
                        vk::AccessFlags2::SHADER_STORAGE_READ
                            | vk::AccessFlags2::SHADER_STORAGE_WRITE,
                    )];
                rec.barrier(&vk::DependencyInfo::default().memory_barriers(&added));
            }
            push[f + 8..f + 12].copy_from_slice(&first.to_ne_bytes());
            push[f + 12..f + 16].copy_from_slice(&end.to_ne_bytes());
            // Each dispatch its own counter (the plan sizes the buffer for its groups).
            push[f + 20..].copy_from_slice(&(i as u32).to_ne_bytes());
            self.compute.dispatch(rec, slot, &push, dispatched);
        }
    }
}

/// The lights each of `groups` dispatches shades, first and end, as even as integers allow and
/// in order; one dispatch of all `lights` (none, or one group) where they are not shared out.
fn light_group_ranges(lights: u32, groups: u32) -> Vec<(u32, u32)> {
    if groups <= 1 {
        return vec![(0, lights)];
    }
    let at = |g: u32| (u64::from(g) * u64::from(lights) / u64::from(groups)) as u32;
    (0..groups).map(|g| (at(g), at(g + 1))).collect()
}

/// The trace kernels' push constants: the frame, then `trace_row_stride`, `trace_check_turns`,
/// `trace_light_first`, `trace_light_end`, `trace_grid` and `trace_work_slot` (bindings.glsl's
/// LAMPA_TRACE_PUSH block): 120 bytes, within the 128 every device has.
const PUSH_BYTES: usize = std::mem::size_of::<GpuFrame>() + 24;

/// The workgroups a dispatch whose kernel takes its work from a counter launches, for a grid of
/// `grid` workgroups: at most 64. lavapipe splits a dispatch's workgroups among its threads (at
/// most Mesa's LP_MAX_THREADS, 32 in the lp_limits.h read) into one run each before any runs,
/// and the first subgroup a thread runs takes units until none is left, so each thread needs one
/// workgroup and the rest find the counter spent: each of those costs its subgroups an atomic,
/// and the bunny's trace pass was the same with 2 or 64 (28.4-29.5 against 28.5-29.6 ms, three
/// alternating runs). Fewer than the grid where that is smaller, as the units are.
pub fn shared_work_groups(grid: u32) -> u32 {
    grid.clamp(1, 64)
}

/// The turns of the loop with which a trace kernel checks that llvmpipe's loop limiter left its
/// loops alone (trace.glsl's `trace_loop_check`): a push constant rather than a literal, so that
/// the compiler cannot unroll the loop away. Cut short, the loop ends after one turn or two (two:
/// NIR peels the first out of the loop, measured with a check of 70,000 turns that ended after
/// two), so it must run three. No more: a turn of it costs llvmpipe about 225 instructions per
/// batch, and 16 turns cost Whitted's frame 2.9% (three: 0.15%; `jit-instructions.sh`).
/// tests/it/stability_traced.rs fails should a driver peel more.
const LOOP_CHECK_TURNS: u32 = 3;

/// The stride of the order the trace kernels take `rows` rows of workgroups in (trace.glsl's
/// trace_group_begin): dispatch row y traces the image's row y * s mod rows. lavapipe gives each
/// thread one contiguous run of a dispatch's workgroups, so the order must spread every such run
/// over the whole image: s near rows / phi (the golden ratio's stride, whose multiples mod rows
/// are the most evenly spread), and coprime to rows, which makes the order a bijection.
pub fn row_stride(rows: u32) -> u32 {
    let gcd = |mut a: u32, mut b: u32| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let start = ((f64::from(rows) * 0.618_034) as u32).max(1);
    // rows - 1 is coprime to rows, so the search ends by it (1 for one row or two).
    (start..rows.max(2))
        .find(|&s| gcd(s, rows) == 1)
        .unwrap_or(1)
}

/// The kernel's camera for `scene`: the basis of `CameraBasis::ray` with the field of view and
/// aspect folded in, and the sub-pixel offsets of its `samples`.
pub fn camera(scene: &crate::Scene, offsets: &[(f64, f64)]) -> GpuTraceCamera {
    let basis = crate::reference::render::camera_basis(&scene.camera);
    let (w, h) = (
        f64::from(scene.output.width.max(1)),
        f64::from(scene.output.height.max(1)),
    );
    let v4 = |v: DVec3| v.as_vec3().extend(0.0);
    let mut sample_offsets = [Vec4::ZERO; 8];
    for (o, &(x, y)) in sample_offsets.iter_mut().zip(offsets) {
        *o = Vec4::new(x as f32, y as f32, 0.0, 0.0);
    }
    GpuTraceCamera {
        forward: v4(basis.forward),
        right: v4(basis.right * basis.tan_half_fov_y * (w / h)),
        up: v4(basis.up * basis.tan_half_fov_y),
        size: Vec4::new(
            w as f32,
            h as f32,
            scene.camera.near as f32,
            scene.camera.far as f32,
        ),
        sample_offsets,
    }
}

/// Levels of the ray tree the ray-count buffer holds: depths 0 to 64, the deepest `max_depth` the
/// scene format allows.
pub const LEVELS: usize = 65;

/// The first of the ray-count buffer's entries for the tree walks' work (trace.glsl's
/// `TRACE_WALK_ENTRY`): after the levels and the loop check's entry.
pub const WALK_ENTRY: usize = LEVELS + 1;

/// Entries (two words each) of the ray-count buffer: the levels, then the one in which a kernel
/// flags a batch that llvmpipe's loop limiter cut short (trace.glsl's `TRACE_LOOP_CHECK_ENTRY`,
/// which is `LEVELS`), then the walks' work ([`WalkCounts`]: four 64-bit counts per query kind).
pub const COUNT_ENTRIES: usize = WALK_ENTRY + 8;

/// Whether the ray-count buffer's words (`COUNT_ENTRIES` entries of two) flag a batch whose loops
/// llvmpipe cut short, so that the frame lost rays.
pub fn loop_limit_reached(words: &[u32]) -> bool {
    words.get(2 * LEVELS).is_some_and(|&w| w != 0)
}

/// The rays of one level of a frame's ray tree.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LevelRays {
    /// Closest-hit rays of this depth: primary rays at depth 0, reflected and refracted deeper.
    pub closest: u64,
    /// Shadow rays cast from the hits of this depth's rays.
    pub shadow: u64,
}

/// The work of one kind of query's walks through the BVH tree in a frame (bvh.glsl's
/// `bvh_walk_work`). A subgroup runs a walk loop until its last lane leaves it, so each turn
/// costs all its lanes: a slot is one lane of one turn, and tests over slots is the share of the
/// loop's lane-turns that tested something (1 where every lane always had a node or primitive to
/// test). A scene with no tree (a list of records) walks no loop: all zero. Where a frame's
/// lights are shared out among dispatches, each dispatch walks the closest-hit rays again, and
/// these count every walk (the rays themselves are counted once).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct WalkWork {
    /// Nodes tested (each with its eight children's boxes).
    pub nodes: u64,
    /// Lane-turns of the node loop.
    pub node_slots: u64,
    /// Primitives tested.
    pub primitives: u64,
    /// Lane-turns of the primitive loop.
    pub primitive_slots: u64,
}

impl WalkWork {
    fn plus(self, o: WalkWork) -> WalkWork {
        WalkWork {
            nodes: self.nodes + o.nodes,
            node_slots: self.node_slots + o.node_slots,
            primitives: self.primitives + o.primitives,
            primitive_slots: self.primitive_slots + o.primitive_slots,
        }
    }
}

/// [`WalkWork`] of the closest-hit queries (primary, reflected, refracted rays) and of the
/// shadow rays.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct WalkCounts {
    /// Closest-hit queries' walks.
    pub closest: WalkWork,
    /// Shadow rays' (any-hit) walks.
    pub shadow: WalkWork,
}

impl WalkCounts {
    /// The counts of the ray-count buffer's walk entries (from [`WALK_ENTRY`]): eight 64-bit
    /// counts, each a low and a high word, closest-hit queries' four first.
    pub fn from_words(words: &[u32]) -> WalkCounts {
        let wide = |i: usize| {
            let word = |k: usize| u64::from(words.get(k).copied().unwrap_or(0));
            word(2 * i) | word(2 * i + 1) << 32
        };
        let work = |q: usize| WalkWork {
            nodes: wide(4 * q),
            node_slots: wide(4 * q + 1),
            primitives: wide(4 * q + 2),
            primitive_slots: wide(4 * q + 3),
        };
        WalkCounts {
            closest: work(0),
            shadow: work(1),
        }
    }
}

/// Rays one frame cast, by kind (SPEC 5's `rays`) and by level of the ray tree, counted on the
/// GPU (trace.glsl's `trace_level_rays`), and the work of their walks.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RayCounts {
    /// Camera rays, one per pixel sample.
    pub primary: u64,
    /// Reflected and refracted.
    pub secondary: u64,
    /// Rays cast towards a light to test whether a hit point is shadowed.
    pub shadow: u64,
    /// Per depth from 0, up to the deepest level that cast a ray (empty when none did); the
    /// kinds above are its sums.
    pub levels: Vec<LevelRays>,
    /// The tree walks' work.
    pub walk: WalkCounts,
}

impl RayCounts {
    /// The counts of the ray-count buffer's words: two per level (closest, shadow), depth 0 first.
    pub fn from_levels(words: &[u32]) -> RayCounts {
        let mut levels: Vec<LevelRays> = words
            .chunks_exact(2)
            .map(|w| LevelRays {
                closest: u64::from(w[0]),
                shadow: u64::from(w[1]),
            })
            .collect();
        while levels.last() == Some(&LevelRays::default()) {
            levels.pop();
        }
        RayCounts::default().plus(&RayCounts {
            levels,
            ..RayCounts::default()
        })
    }

    /// These counts and `other`'s, level by level (the jittered passes of one frame).
    pub fn plus(&self, other: &RayCounts) -> RayCounts {
        let n = self.levels.len().max(other.levels.len());
        let at = |c: &RayCounts, d: usize| c.levels.get(d).copied().unwrap_or_default();
        let levels: Vec<LevelRays> = (0..n)
            .map(|d| LevelRays {
                closest: at(self, d).closest + at(other, d).closest,
                shadow: at(self, d).shadow + at(other, d).shadow,
            })
            .collect();
        RayCounts {
            primary: levels.first().map_or(0, |l| l.closest),
            secondary: levels.iter().skip(1).map(|l| l.closest).sum(),
            shadow: levels.iter().map(|l| l.shadow).sum(),
            levels,
            walk: WalkCounts {
                closest: self.walk.closest.plus(other.walk.closest),
                shadow: self.walk.shadow.plus(other.walk.shadow),
            },
        }
    }

    /// All rays of the frame, of every kind.
    pub fn total(&self) -> u64 {
        self.primary + self.secondary + self.shadow
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The groups cover every light once, in order, as evenly as integers allow.
    #[test]
    fn light_groups_share_the_lights_out_evenly_and_in_order() {
        assert_eq!(light_group_ranges(0, 1), [(0, 0)]);
        assert_eq!(light_group_ranges(7, 1), [(0, 7)]);
        assert_eq!(light_group_ranges(5, 2), [(0, 2), (2, 5)]);
        for lights in 1..200u32 {
            for groups in 2..=lights.min(40) {
                let r = light_group_ranges(lights, groups);
                assert_eq!(r.len(), groups as usize);
                assert_eq!((r[0].0, r[r.len() - 1].1), (0, lights));
                for w in r.windows(2) {
                    assert_eq!(w[0].1, w[1].0);
                }
                let sizes: Vec<u32> = r.iter().map(|(a, b)| b - a).collect();
                let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
                assert!(
                    *lo >= 1 && hi - lo <= 1,
                    "{lights} lights in {groups}: {sizes:?}"
                );
            }
        }
    }

    /// Every row is traced exactly once in the order of every row count the scene format allows
    /// (output.height up to 65,536 at 8 pixel rows per workgroup), and the shader's remainder
    /// (trace.glsl's trace_group_begin, an f32 quotient and two corrections) is exact there.
    #[test]
    fn the_row_order_is_a_bijection_whose_shader_remainder_is_exact() {
        for rows in 1..=8192u32 {
            let s = row_stride(rows);
            assert!(s >= 1 && (s < rows || rows <= 2), "rows {rows}: stride {s}");
            let mut seen = vec![false; rows as usize];
            for y in 0..rows {
                let p = (y * s) as i32;
                let n = rows as i32;
                let mut r = p - n * ((p as f32) / (n as f32)) as i32;
                r += if r < 0 { n } else { 0 };
                r -= if r >= n { n } else { 0 };
                assert_eq!(r as u32, (y * s) % rows, "rows {rows}, y {y}");
                assert!(!seen[r as usize], "rows {rows}: row {r} twice");
                seen[r as usize] = true;
            }
        }
    }

    /// Each half of the dispatch (lavapipe's two threads here) takes rows from all over the image:
    /// in every eighth of its rows, each half has between a third and two thirds.
    #[test]
    fn each_half_of_the_row_order_spreads_over_the_image() {
        for rows in [15u32, 30, 60, 64, 100, 135, 2048] {
            let s = row_stride(rows);
            let first: Vec<u32> = (0..rows / 2).map(|y| (y * s) % rows).collect();
            for band in 0..8 {
                let (lo, hi) = (band * rows / 8, (band + 1) * rows / 8);
                let mine = first.iter().filter(|&&r| r >= lo && r < hi).count() as f64;
                let all = f64::from(hi - lo);
                assert!(
                    mine >= (all / 3.0).floor() && mine <= (2.0 * all / 3.0).ceil(),
                    "rows {rows}, band {band}: {mine} of {all}"
                );
            }
        }
    }

    #[test]
    fn kinds_are_the_sums_of_the_levels() {
        let words = [10, 7, 4, 3, 0, 1, 0, 0, 0, 0];
        let c = RayCounts::from_levels(&words);
        assert_eq!((c.primary, c.secondary, c.shadow), (10, 4, 11));
        assert_eq!(c.levels.len(), 3, "trailing empty levels are dropped");
        let twice = c.plus(&RayCounts::from_levels(&words[..4]));
        assert_eq!((twice.primary, twice.secondary, twice.shadow), (20, 8, 21));
        assert_eq!(
            twice.levels[2],
            LevelRays {
                closest: 0,
                shadow: 1
            }
        );
        assert_eq!(RayCounts::from_levels(&[0; 8]), RayCounts::default());
    }

    /// Each walk count is a 64-bit sum of a low and a high word, in the order the kernel writes
    /// them (trace.glsl's `trace_count_end`), and frames' counts add up.
    #[test]
    fn walk_counts_are_wide_sums_in_the_kernels_order() {
        let mut words = [0u32; 16];
        for (i, w) in words.chunks_exact_mut(2).enumerate() {
            w[0] = 10 + i as u32;
            w[1] = u32::from(i == 5);
        }
        let w = WalkCounts::from_words(&words);
        assert_eq!(
            w.closest,
            WalkWork {
                nodes: 10,
                node_slots: 11,
                primitives: 12,
                primitive_slots: 13
            }
        );
        assert_eq!(w.shadow.nodes, 14);
        assert_eq!(w.shadow.node_slots, (1 << 32) + 15);
        assert_eq!(w.shadow.primitive_slots, 17);
        let one = RayCounts {
            walk: w,
            ..RayCounts::default()
        };
        let two = one.plus(&one);
        assert_eq!(two.walk.shadow.node_slots, 2 * ((1 << 32) + 15));
        assert_eq!(two.walk.closest.primitives, 24);
        assert_eq!(WalkCounts::from_words(&[]), WalkCounts::default());
    }
}
