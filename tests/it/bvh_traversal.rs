//! `shaders/include/bvh.glsl` on lavapipe against the CPU: the same rays through the same
//! flattened BVH must give the same hits (primitive, distance, normals) as the CPU twin of the
//! traversal with primitives tested in double precision (`lampa::bvh::traverse`), and a closed
//! mesh must not leak (the watertight triangle test).

use crate::common;

use crate::common::rng::{Draw, XorShift as Rng};
use ash::vk;
use glam::{DVec3, Vec3, Vec4};
use gpu_allocator::MemoryLocation;
use lampa::bvh::traverse::{self, Work};
use lampa::bvh::{Bvh, Preset, Primitive};
use lampa::gpu::commands::Commands;
use lampa::gpu::compute::{Binding, ComputeDesc, ComputePipeline};
use lampa::gpu::pipeline::SpecConstants;
use lampa::gpu::{Buffer, Context};
use std::sync::Arc;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuRay {
    origin: Vec4,
    dir: Vec4,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct GpuResult {
    hit: Vec4,
    position: Vec4,
    geometric: Vec4,
    shading: Vec4,
}

struct Answer {
    hit: Option<(f32, u32)>,
    material: u32,
    any: bool,
    nodes: u32,
    position: Vec3,
    geometric: Vec3,
    shading: Vec3,
}

/// With `small` the walk's stack entries are one word each (bvh.glsl's `BVH_SMALL`, which the plan
/// sets where [`Bvh::small`]), else two.
fn trace_on_gpu(
    ctx: &Arc<Context>,
    bvh: &Bvh,
    rays: &[(Vec3, Vec3, f32)],
    small: bool,
) -> Vec<Answer> {
    let gpu_rays: Vec<GpuRay> = rays
        .iter()
        .map(|&(o, d, t_max)| GpuRay {
            origin: o.extend(t_max),
            dir: d.extend(0.0),
        })
        .collect();
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let texels = vk::BufferUsageFlags::STORAGE_TEXEL_BUFFER | vk::BufferUsageFlags::UNIFORM_BUFFER;
    let buffers = [
        Buffer::with_data(ctx, "rays", bytemuck::cast_slice(&gpu_rays), storage).unwrap(),
        Buffer::new(
            ctx,
            "results",
            std::mem::size_of_val(gpu_rays.as_slice()) as u64 * 2,
            storage,
            MemoryLocation::GpuToCpu,
        )
        .unwrap(),
        Buffer::with_data(ctx, "bvh nodes", bytemuck::cast_slice(&bvh.nodes), texels).unwrap(),
        Buffer::with_data(
            ctx,
            "bvh primitives",
            bytemuck::cast_slice(&bvh.primitives),
            texels,
        )
        .unwrap(),
        Buffer::with_data(
            ctx,
            "bvh normals",
            bytemuck::cast_slice(&bvh.normals),
            texels,
        )
        .unwrap(),
        Buffer::with_data(
            ctx,
            "bvh root box",
            bytemuck::bytes_of(&bvh.root_box()),
            vk::BufferUsageFlags::UNIFORM_BUFFER,
        )
        .unwrap(),
    ];
    use lampa::shaders::{binding, spec_id};
    assert!(!small || bvh.small(), "{} nodes", bvh.nodes.len());
    let mut spec = SpecConstants::default()
        .u32(spec_id::BVH_STACK_SIZE, "BVH_STACK_SIZE", bvh.depth)
        .u32(spec_id::BVH_SMALL, "BVH_SMALL", small as u32);
    if bvh.list.is_some() || bvh.beside.is_some() {
        let [triangles, spheres, rectangles] = bvh.listed();
        spec = spec
            .u32(spec_id::LIST_TRIANGLES, "LIST_TRIANGLES", triangles)
            .u32(spec_id::LIST_SPHERES, "LIST_SPHERES", spheres)
            .u32(spec_id::LIST_RECTANGLES, "LIST_RECTANGLES", rectangles)
            .u32(
                spec_id::LIST_BESIDE_TREE,
                "LIST_BESIDE_TREE",
                bvh.beside.is_some() as u32,
            );
        for c in lampa::plan::list_specialisation(bvh) {
            spec = spec.u32(c.id, &c.name, c.value);
        }
    }
    // Bindings 0..=4 as listed below; 5..=8, 10 and 11 are other kernels' (unused here); 9 is the
    // list's uniform block, bound for a tree too (the shader declares it either way), and 12 the
    // root's box.
    let mut bindings = vec![
        Binding::StorageBuffer,
        Binding::StorageBuffer,
        Binding::TexelBuffer,
        Binding::TexelBuffer,
        Binding::TexelBuffer,
    ];
    bindings.resize(binding::BVH_LIST as usize, Binding::StorageBuffer);
    bindings.push(Binding::UniformBuffer);
    bindings.resize(binding::BVH_ROOT as usize, Binding::StorageBuffer);
    bindings.push(Binding::UniformBuffer);
    let mut compute = ComputePipeline::new(
        ctx,
        &ComputeDesc {
            name: "bvh rays",
            code: lampa::shaders::TEST_BVH_RAYS_COMP,
            spec: &spec,
            bindings: &bindings,
            push_constant_bytes: 0,
            sets: 1,
            full_subgroups: false,
        },
    )
    .unwrap();
    for (b, buffer) in [
        binding::BVH_TEST_RAYS,
        binding::BVH_TEST_RESULTS,
        binding::BVH_NODES,
        binding::BVH_PRIMITIVES,
        binding::BVH_NORMALS,
    ]
    .into_iter()
    .zip(&buffers)
    {
        if [
            binding::BVH_NODES,
            binding::BVH_PRIMITIVES,
            binding::BVH_NORMALS,
        ]
        .contains(&b)
        {
            compute.bind_texel_buffer(0, b, buffer).unwrap();
        } else {
            compute.bind_buffer(0, b, buffer);
        }
    }
    let list_bytes = lampa::bvh::LIST_LIMIT * std::mem::size_of::<lampa::bvh::GpuPrimitive>();
    compute.bind_uniform_buffer(0, binding::BVH_LIST, &buffers[3], list_bytes as u64);
    let root_bytes = std::mem::size_of::<lampa::bvh::GpuRootBox>() as u64;
    compute.bind_uniform_buffer(0, binding::BVH_ROOT, &buffers[5], root_bytes);
    let mut commands = Commands::new(ctx, 1).unwrap();
    let mut rec = commands.begin(0).unwrap();
    compute.dispatch(&mut rec, 0, &[], [(rays.len() as u32).div_ceil(64), 1, 1]);
    let to_host = [vk::MemoryBarrier2::default()
        .src_stage_mask(vk::PipelineStageFlags2::COMPUTE_SHADER)
        .src_access_mask(vk::AccessFlags2::SHADER_STORAGE_WRITE)
        .dst_stage_mask(vk::PipelineStageFlags2::HOST)
        .dst_access_mask(vk::AccessFlags2::HOST_READ)];
    rec.barrier(&vk::DependencyInfo::default().memory_barriers(&to_host));
    commands.submit(rec).unwrap();
    commands.wait(0, "the BVH rays").unwrap();
    let results: Vec<GpuResult> = bytemuck::cast_slice(buffers[1].read().unwrap()).to_vec();
    results
        .iter()
        .take(rays.len())
        .map(|r| {
            let prim = r.hit.y.to_bits();
            Answer {
                hit: (prim != u32::MAX).then_some((r.hit.x, prim)),
                material: r.hit.z.to_bits(),
                any: r.hit.w.to_bits() == 1,
                nodes: r.position.w.to_bits(),
                position: r.position.truncate(),
                geometric: r.geometric.truncate(),
                shading: r.shading.truncate(),
            }
        })
        .collect()
}

/// The shipped spheres scene (tessellated meshes are not in it: its spheres are exact), plus the
/// room (a teapot mesh, planes), in one list of primitives around the spheres' camera.
fn scene_primitives() -> (Vec<Primitive>, DVec3) {
    let mut all = Vec::new();
    let mut eye = DVec3::ZERO;
    for (i, name) in ["spheres", "room"].iter().enumerate() {
        let scene = common::scenes::shipped(name);
        if i == 0 {
            eye = scene.camera.eye;
        }
        let world = lampa::scene::tessellate::build_world(&scene);
        all.extend(lampa::bvh::primitives(&scene, &world));
    }
    (all, eye)
}

#[test]
fn gpu_traversal_gives_the_cpu_hits() {
    let ctx = common::context();
    let (prims, eye) = scene_primitives();
    assert!(prims.iter().any(|p| matches!(p, Primitive::Sphere { .. })));
    assert!(prims
        .iter()
        .any(|p| matches!(p, Primitive::Rectangle { .. })));
    let materials: Vec<u32> = (0..64).map(|i| 100 + i).collect();
    // obvhs's tree and lampa's Morton tree, in the same layout. Beside triangles a tree takes
    // its rectangles as triangle pairs, so the scene without its triangles keeps rectangles in a
    // tree too (build makes a tree of any size; only the plan picks a list).
    let no_triangles: Vec<Primitive> = prims
        .iter()
        .filter(|p| !matches!(p, Primitive::Triangle { .. }))
        .cloned()
        .collect();
    for preset in [Preset::Fast, Preset::Morton] {
        let bvh = lampa::bvh::build(&prims, eye, &materials, preset).unwrap();
        assert!(!bvh.has_kind(lampa::bvh::PRIM_RECTANGLE));
        assert!(bvh.small());
        assert_gpu_gives_the_cpu_hits(&ctx, &bvh, &prims, eye, 6000, true);
        // Two-word stack entries, as a tree of more than SMALL_NODES nodes has them.
        assert_gpu_gives_the_cpu_hits(&ctx, &bvh, &prims, eye, 2000, false);
        let bvh = lampa::bvh::build(&no_triangles, eye, &materials, preset).unwrap();
        assert!(bvh.has_kind(lampa::bvh::PRIM_RECTANGLE));
        assert_gpu_gives_the_cpu_hits(&ctx, &bvh, &no_triangles, eye, 3000, bvh.small());
        // The planes of both scenes in a list beside the tree of the rest (raytrace mode's plan).
        let bvh = lampa::bvh::build_with_list_beside(
            &prims,
            eye,
            &materials,
            preset,
            lampa::bvh::BESIDE_LIMIT,
        )
        .unwrap();
        assert_eq!(bvh.beside, Some([0, 0, 7]));
        assert_gpu_gives_the_cpu_hits(&ctx, &bvh, &prims, eye, 3000, true);
    }
}

/// A tree of 65,536 primitives or more is collapsed a subtree a thread under a root lampa writes
/// (src/bvh/split.rs; src/bvh/collapse.rs for the Morton tree, two levels deep here): the GPU
/// walks the joined, rebased subtrees as the CPU twin does.
#[test]
fn gpu_traversal_of_a_tree_collapsed_in_subtrees_gives_the_cpu_hits() {
    let ctx = common::context();
    let (mut prims, eye) = scene_primitives();
    let mesh = lampa::scene::tessellate::sphere(DVec3::new(0.5, 1.0, -2.0), 1.5, 270);
    prims.extend(mesh.triangles.iter().map(|t| Primitive::Triangle {
        positions: t.map(|i| mesh.positions[i as usize]),
        normals: t.map(|i| mesh.normals[i as usize]),
        material: 1,
    }));
    assert!(prims.len() >= 1 << 16, "{} primitives", prims.len());
    let materials: Vec<u32> = (0..64).map(|i| 100 + i).collect();
    for preset in [Preset::Fast, Preset::Morton] {
        let bvh = lampa::bvh::build(&prims, eye, &materials, preset).unwrap();
        assert_gpu_gives_the_cpu_hits(&ctx, &bvh, &prims, eye, 3000, bvh.small());
    }
}

#[test]
fn gpu_list_walk_gives_the_cpu_hits() {
    let ctx = common::context();
    // Every kind, and as many records as a list holds (each kind's loop unrolled in the shader).
    let (all, eye) = scene_primitives();
    let mut prims = Vec::new();
    let triangle = |p: &&Primitive| matches!(p, Primitive::Triangle { .. });
    let sphere = |p: &&Primitive| matches!(p, Primitive::Sphere { .. });
    let rectangle = |p: &&Primitive| matches!(p, Primitive::Rectangle { .. });
    prims.extend(all.iter().filter(triangle).take(5).cloned());
    prims.extend(all.iter().filter(sphere).take(6).cloned());
    prims.extend(all.iter().filter(rectangle).take(5).cloned());
    assert_eq!(prims.len(), lampa::bvh::LIST_LIMIT);
    let materials: Vec<u32> = (0..64).map(|i| 100 + i).collect();
    let bvh = lampa::bvh::build_list(&prims, eye, &materials).unwrap();
    assert_eq!(bvh.list, Some([5, 6, 5]));
    assert_gpu_gives_the_cpu_hits(&ctx, &bvh, &prims, eye, 3000, bvh.small());
}

/// `count` random rays through `bvh` (built from `prims` around `eye`): the GPU's hits against
/// the CPU twin's (`small` as for [`trace_on_gpu`]).
fn assert_gpu_gives_the_cpu_hits(
    ctx: &Arc<Context>,
    bvh: &Bvh,
    prims: &[Primitive],
    eye: DVec3,
    count: usize,
    small: bool,
) {
    let (lo, hi) = prims.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| {
            let (a, b) = p.bounds();
            (lo.min(a), hi.max(b))
        },
    );
    let (lo, hi) = (lo - eye, hi - eye);
    let mut rng = Rng(42);
    let mut rays = Vec::new();
    for i in 0..count {
        // Camera rays, rays from inside the scene, and shadow-like rays with a finite t_max.
        let origin = if i % 3 == 0 {
            DVec3::ZERO
        } else {
            rng.point(lo, hi)
        };
        let dir = (rng.point(lo, hi) - origin).normalize();
        let t_max = if i % 3 == 2 {
            rng.range(0.5, 10.0)
        } else {
            f64::from(f32::MAX)
        };
        rays.push((origin.as_vec3(), dir.as_vec3(), t_max as f32));
    }
    let answers = trace_on_gpu(ctx, bvh, &rays, small);
    common::assert_no_validation_messages(ctx);

    let (mut hits, mut other_primitive, mut hit_or_miss, mut cpu_nodes, mut gpu_nodes) =
        (0, 0, 0, 0u64, 0u64);
    for (i, (&(o, d, t_max), gpu)) in rays.iter().zip(&answers).enumerate() {
        let mut work = Work::default();
        let cpu = traverse::closest(bvh, o, d, f64::from(t_max), &mut work);
        cpu_nodes += u64::from(work.nodes);
        gpu_nodes += u64::from(gpu.nodes);
        assert_eq!(
            gpu.any,
            gpu.hit.is_some(),
            "ray {i}: any-hit and closest-hit disagree"
        );
        match (cpu, gpu.hit) {
            (None, None) => {}
            (Some(c), Some((t, prim))) => {
                hits += 1;
                // f32 against f64 arithmetic on the same f32 data, at distances of 1 to 20: a
                // few ulps of the coordinates (1e-6 relative) times the conditioning of a
                // slanted hit stays well inside 1e-4 relative.
                let tolerance = 1e-4 * c.t.max(1.0);
                if prim != c.primitive {
                    // Only where two primitives meet at the same distance: a shared edge, or
                    // two coplanar ones overlapping (the two scenes' floors, each two triangles),
                    // where f32 and f64 arithmetic may pick either. The GPU's primitive must
                    // really be there, and only picks between primitives in different planes
                    // count against the budget below.
                    assert!(
                        (f64::from(t) - c.t).abs() <= tolerance,
                        "ray {i}: {t} {c:?}"
                    );
                    let (p, q) = (
                        &bvh.primitives[prim as usize],
                        &bvh.primitives[c.primitive as usize],
                    );
                    // In f64 the GPU's primitive is met at the same distance, or (on its edge)
                    // missed.
                    let tp = lampa::bvh::intersect_f64(p, o.as_dvec3(), d.as_dvec3(), 1e30);
                    assert!(
                        tp.is_none_or(|(tp, _, _)| (tp - c.t).abs() <= tolerance),
                        "ray {i}: primitive {prim} at {tp:?}, not {}",
                        c.t
                    );
                    if !coplanar(p, q) {
                        other_primitive += 1;
                    }
                    continue;
                }
                assert!(
                    (f64::from(t) - c.t).abs() <= tolerance,
                    "ray {i}: t {t}, cpu {c:?}"
                );
                let p = &bvh.primitives[prim as usize];
                assert_eq!(gpu.material, p.material(), "ray {i}");
                let expected = (o.as_dvec3() + c.t * d.as_dvec3()).as_vec3();
                assert!(
                    (gpu.position - expected).length() <= 1e-4 * c.t.max(1.0) as f32,
                    "ray {i}: position {} against {expected}",
                    gpu.position
                );
                for n in [gpu.geometric, gpu.shading] {
                    assert!((n.length() - 1.0).abs() < 1e-5, "ray {i}: normal {n}");
                }
                assert!(
                    gpu.geometric.dot(gpu.shading) > 0.0 || p.kind() == lampa::bvh::PRIM_TRIANGLE
                );
            }
            (c, g) => {
                // A hit the other side misses can only graze a silhouette or end at t_max.
                hit_or_miss += 1;
                let t = c.map(|c| c.t).or(g.map(|g| f64::from(g.0))).unwrap();
                assert!(
                    hit_or_miss <= rays.len() / 1000,
                    "ray {i}: cpu {c:?}, gpu {g:?} (t {t}, t_max {t_max})"
                );
            }
        }
    }
    assert!(hits > rays.len() / 3, "the rays meet the scene: {hits}");
    assert!(
        other_primitive <= rays.len() / 500,
        "{other_primitive} rays on other primitives"
    );
    // The GPU and the CPU twin visit the same nodes (none for a list); FMA contraction on the
    // GPU may flip a box test on its boundary now and then.
    if bvh.list.is_some() {
        assert_eq!((gpu_nodes, cpu_nodes), (0, 0));
        return;
    }
    let ratio = gpu_nodes as f64 / cpu_nodes as f64;
    assert!(
        (ratio - 1.0).abs() < 0.01,
        "node visits: gpu {gpu_nodes}, cpu {cpu_nodes}"
    );
}

/// Whether two triangle records lie in one plane (a rectangle's halves, or overlapping floors).
fn coplanar(p: &lampa::bvh::GpuPrimitive, q: &lampa::bvh::GpuPrimitive) -> bool {
    use lampa::bvh::PRIM_TRIANGLE;
    if p.kind() != PRIM_TRIANGLE || q.kind() != PRIM_TRIANGLE {
        return false;
    }
    let corner = |r: &lampa::bvh::GpuPrimitive, k: usize| {
        DVec3::new(
            f64::from(r.rows[k][0]),
            f64::from(r.rows[k][1]),
            f64::from(r.rows[k][2]),
        )
    };
    let normal = |r| {
        (corner(r, 1) - corner(r, 0))
            .cross(corner(r, 2) - corner(r, 0))
            .normalize()
    };
    let (np, nq) = (normal(p), normal(q));
    np.dot(nq).abs() > 1.0 - 1e-9
        && (0..3).all(|k| (corner(q, k) - corner(p, 0)).dot(np).abs() < 1e-5)
}

#[test]
fn a_closed_mesh_does_not_leak_through_shared_edges_or_vertices() {
    let ctx = common::context();
    let mesh = lampa::scene::tessellate::sphere(DVec3::new(0.3, -0.2, 0.1), 1.0, 24);
    let centre = DVec3::new(0.3, -0.2, 0.1);
    let prims: Vec<Primitive> = mesh
        .triangles
        .iter()
        .map(|t| Primitive::Triangle {
            positions: t.map(|i| mesh.positions[i as usize]),
            normals: t.map(|i| mesh.normals[i as usize]),
            material: 0,
        })
        .collect();
    let eye = DVec3::new(0.0, 0.0, 4.0);
    let bvh = lampa::bvh::build(&prims, eye, &[0], Preset::Fast).unwrap();
    // From the centre towards every vertex and every edge midpoint (the rays most likely to slip
    // between triangles), and towards random points.
    let mut targets: Vec<DVec3> = mesh.positions.clone();
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (
                mesh.positions[t[k] as usize],
                mesh.positions[t[(k + 1) % 3] as usize],
            );
            targets.push(0.5 * (a + b));
        }
    }
    let mut rng = Rng(7);
    for _ in 0..2000 {
        targets.push(rng.point(DVec3::splat(-2.0), DVec3::splat(2.0)));
    }
    let origin = (centre - eye).as_vec3();
    let rays: Vec<_> = targets
        .iter()
        .filter_map(|&p| {
            let d = (p - eye).as_vec3() - origin;
            (d.length() > 1e-3).then(|| (origin, d.normalize(), f32::MAX))
        })
        .collect();
    let answers = trace_on_gpu(&ctx, &bvh, &rays, bvh.small());
    common::assert_no_validation_messages(&ctx);
    for (i, a) in answers.iter().enumerate() {
        let (t, _) = a
            .hit
            .unwrap_or_else(|| panic!("ray {i} ({:?}) leaked", rays[i].1));
        // The inscribed polyhedron is between cos(pi/12) and 1 of the radius from the centre.
        assert!((0.96..=1.0001).contains(&t), "ray {i}: t {t}");
    }
}

/// A closed box of six rectangles, each wall its own record, leaks nowhere along its seams: rays
/// from points inside towards its edges and corners all hit a wall (the margin that
/// lampa::bvh::RECTANGLE_MARGIN names), in a list scene and in a list beside a tree.
#[test]
fn walls_that_meet_at_an_edge_do_not_leak_at_the_seam() {
    let ctx = common::context();
    let (lo, hi) = (DVec3::new(-4.0, 0.0, -4.0), DVec3::new(4.0, 5.0, 4.0));
    let centre = 0.5 * (lo + hi);
    let half = 0.5 * (hi - lo);
    let mut walls = Vec::new();
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let mut normal = DVec3::ZERO;
            normal[axis] = -sign;
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut c = centre;
            c[axis] += sign * half[axis];
            let (mut half_u, mut half_v) = (DVec3::ZERO, DVec3::ZERO);
            half_u[u] = half[u];
            half_v[v] = half[v];
            walls.push(Primitive::Rectangle {
                center: c,
                half_u,
                half_v,
                normal,
                material: 0,
            });
        }
    }
    let teapot_stand_in = Primitive::Triangle {
        positions: [
            DVec3::new(-0.5, 1.0, 0.0),
            DVec3::new(0.5, 1.0, 0.0),
            DVec3::new(0.0, 2.0, 0.0),
        ],
        normals: [DVec3::Z; 3],
        material: 0,
    };
    let eye = DVec3::new(0.7, 2.6, 3.9);
    let mut rng = Rng(11);
    // Points on every edge of the box: its twelve edges, each at its ends, its middle and at
    // random along it.
    let mut targets = Vec::new();
    for _ in 0..400 {
        let mut p = DVec3::ZERO;
        let free = (rng.next() * 3.0) as usize;
        for k in 0..3 {
            p[k] = if k == free {
                rng.range(lo[k], hi[k])
            } else if rng.next() < 0.5 {
                lo[k]
            } else {
                hi[k]
            };
        }
        targets.push(p);
    }
    let origins = [
        eye,
        centre,
        DVec3::new(-3.9, 0.1, 3.9),
        DVec3::new(3.0, 4.5, -2.0),
    ];
    let mut rays = Vec::new();
    for o in origins {
        for &p in &targets {
            let d = (p - o).normalize();
            rays.push(((o - eye).as_vec3(), d.as_vec3(), f32::MAX));
        }
    }
    let mut beside_prims = walls.clone();
    beside_prims.push(teapot_stand_in);
    let list = lampa::bvh::build_list(&walls, eye, &[0]).unwrap();
    let beside = lampa::bvh::build_with_list_beside(
        &beside_prims,
        eye,
        &[0],
        Preset::Fast,
        lampa::bvh::BESIDE_LIMIT,
    )
    .unwrap();
    assert_eq!(beside.beside, Some([0, 0, 6]));
    for bvh in [&list, &beside] {
        let answers = trace_on_gpu(&ctx, bvh, &rays, bvh.small());
        common::assert_no_validation_messages(&ctx);
        let leaks = answers.iter().filter(|a| a.hit.is_none()).count();
        assert_eq!(
            leaks,
            0,
            "{leaks} of {} rays at the seams leaked",
            rays.len()
        );
    }
}
