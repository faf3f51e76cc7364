//! The renderer's streaming API, as `lampa view` uses it (issue 13): frames submitted without
//! waiting, collected in order when their slot comes round or at a flush, and the newest one
//! read back equal to `render` of the same time.

use crate::common;
use lampa::scene::Mode;
use lampa::{Renderer, Scene};

fn room(mode: Mode, width: u32, height: u32) -> Scene {
    let mut scene = Scene::room().unwrap();
    scene.output.width = width;
    scene.output.height = height;
    scene.render.mode = mode;
    // One sample: the traced modes jitter on the host beyond that, which no stream can do.
    scene.output.samples = 1;
    scene
}

#[test]
fn streamed_frames_are_collected_in_order_and_the_newest_is_the_render_of_its_time() {
    let ctx = common::context();
    for mode in [Mode::Raster, Mode::Raytrace] {
        let scene = room(mode, 48, 36);
        // Counting its rays, as `lampa view` does for its title.
        let counting = lampa::plan::PlanOptions {
            count_rays: true,
            ..Default::default()
        };
        let mut streamed = Renderer::with_options(ctx.clone(), scene.clone(), counting).unwrap();
        let times = [0.0, 0.04, 0.08, 0.12, 0.16];
        let mut collected = Vec::new();
        for (k, &t) in times.iter().enumerate() {
            let done = streamed.submit_frame(t, None).unwrap();
            // Two slots: nothing comes back until the third submission reuses the first slot.
            assert_eq!(done.is_some(), k >= 2, "{mode:?} frame {k}");
            collected.extend(done);
            assert_eq!(streamed.in_flight(), (k + 1).min(2));
            assert!(
                streamed.latest_frame().unwrap().is_none(),
                "a frame is in flight: the newest cannot be read yet"
            );
        }
        collected.extend(streamed.flush().unwrap());
        assert_eq!(streamed.in_flight(), 0);
        assert_eq!(
            collected
                .iter()
                .map(|c| (c.frame, c.time))
                .collect::<Vec<_>>(),
            times
                .iter()
                .enumerate()
                .map(|(k, &t)| (k as u64, t))
                .collect::<Vec<_>>()
        );
        assert!(collected.iter().all(|c| c.gpu_ms > 0.0));
        assert_eq!(
            collected.iter().all(|c| c.rays.is_some()),
            mode == Mode::Raytrace,
            "the traced frames count their rays"
        );
        let newest = streamed.latest_frame().unwrap().expect("flushed").clone();
        // Same device, same plan and pipelines: the frame is bit for bit the offscreen one.
        let mut fresh = Renderer::with_options(ctx.clone(), scene, counting).unwrap();
        assert_eq!(newest, fresh.render(0.16).unwrap(), "{mode:?}");
        // The offscreen path after a stream still renders, its own time.
        assert_eq!(
            streamed.render(0.04).unwrap(),
            fresh.render(0.04).unwrap(),
            "{mode:?}"
        );
        assert!(
            streamed.latest_frame().unwrap().is_none(),
            "render reused the slots"
        );
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_stream_refuses_a_jittered_plan() {
    let ctx = common::context();
    let mut scene = room(Mode::Hybrid, 16, 12);
    scene.output.samples = 4;
    let mut jittered = Renderer::new(ctx.clone(), scene).unwrap();
    assert!(jittered.plan().sampling.jitter_passes > 1);
    let e = jittered.submit_frame(0.0, None).unwrap_err();
    assert!(matches!(e, lampa::Error::Usage(_)), "{e}");
    assert!(e.to_string().contains("jittered"), "{e}");
    assert_eq!(jittered.in_flight(), 0);
    common::assert_no_validation_messages(&ctx);
}
