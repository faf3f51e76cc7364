//! The precision study's extreme ends under validation (the table in README, `cargo bench --bench
//! precision`): the scene moved 10^6 units off the origin and scaled by 10^-4 and 10^6, in raster
//! (vertex and pixel shading) and raytrace mode, each held to the f64 reference within what the
//! study measured; and hybrid scaled by 10^11 and 10^-10, where facet normals came out zero (the
//! squares in length() left f32's range) and the glass speckled, before safe_normalize rescaled.

#[path = "../benches/precision_study.rs"]
mod study;

use crate::common;
// The stage precision_study.rs builds its scene on (`super::scenes` there).
use crate::common::scenes;
use study::{Case, Errors, StudyMode};

const WIDTH: u32 = 48;
const HEIGHT: u32 = 36;

fn measure(case: &Case, mode: StudyMode) -> Errors {
    let ctx = common::context();
    let e = study::measure(&ctx, case, mode, WIDTH, HEIGHT)
        .unwrap_or_else(|e| panic!("{} {}: {e}", mode.name(), case.label));
    assert_eq!(e.non_finite, 0, "{} {}: {e:?}", mode.name(), case.label);
    e
}

#[test]
fn extreme_offsets_and_scales_stay_within_the_studys_bounds() {
    let cases = [
        Case::offset(6, "offset 1e6"),
        Case::scale(-4, "scale 1e-4"),
        Case::scale(6, "scale 1e6"),
    ];
    for mode in [
        StudyMode::RasterVertex,
        StudyMode::RasterPixel,
        StudyMode::Raytrace,
    ] {
        for case in &cases {
            let e = measure(case, mode);
            let what = format!("{} {}: {e:?}", mode.name(), case.label);
            // Measured at this size: max 1.7e-5 (vertex), 4.8e-6 (pixel), 1.4e-5 (raytrace), the
            // same as the unmoved scene's: camera-relative coordinates leave only f32's rounding
            // of the light model. 1e-4 is 6x the largest and 40x under an 8-bit step; a spawn
            // or normal gone wrong (acne, speckle) costs tenths.
            assert!(e.max <= 1e-4, "{what}");
            // Measured 1.4e-6 at most; the rounding noise of colours near 1 is 6e-8 an op.
            assert!(e.p99 <= 1e-5, "{what}");
            // No pixel of the PNG moves by more than lavapipe's own 1-LSB rounding.
            assert_eq!(e.over_one_step, 0.0, "{what}");
        }
    }
    common::assert_no_validation_messages(&common::context());
}

#[test]
fn hybrid_facet_normals_survive_scales_of_1e11_and_1e_10() {
    for case in [
        Case::scale(11, "scale 1e11"),
        Case::scale(-10, "scale 1e-10"),
    ] {
        let e = measure(&case, StudyMode::Hybrid);
        let what = format!("hybrid {}: {e:?}", case.label);
        // Measured: max 1.2e-4 and p99 3.5e-5 at every scale from 1e-12 to 1e13, the G-buffer's
        // 16-bit normals' error (README, Hybrid mode). Before the fix: p99 0.04 to 0.34 and 3 to
        // 7% of the pixels off by more than an 8-bit step (speckled glass).
        assert!(e.max <= 1e-3, "{what}");
        assert!(e.p99 <= 1e-4, "{what}");
        assert_eq!(e.over_one_step, 0.0, "{what}");
    }
    common::assert_no_validation_messages(&common::context());
}
