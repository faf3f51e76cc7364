//! The precision study (issue 9 point 6): the f32 GPU image against the f64 reference as the scene
//! is moved away from the origin (10^0 to 10^6 units along a direction that is no axis) and scaled
//! (10^-4 to 10^6, camera and lights with it, attenuation rescaled so the image stays the same),
//! in raster (vertex and pixel shading), hybrid and raytrace mode. Prints a Markdown table.
//!
//! ```text
//! cargo bench --bench precision [-- --width W --height H --wide]
//! ```
//!
//! `--wide` adds placements past the product's range (offsets to 10^14, scales 10^-12 to 10^18)
//! to show where single precision, or the scene's own double precision, gives out.
//! `LAMPA_VALIDATION=1` runs it under the validation layer.

#[path = "../it/common/scenes.rs"]
mod scenes;
#[path = "precision_study.rs"]
mod study;

use lampa::{Context, ContextOptions};
use std::process::ExitCode;
use std::sync::Arc;
use study::StudyMode;

struct Options {
    width: u32,
    height: u32,
    wide: bool,
}

fn options() -> Result<Options, String> {
    let mut o = Options {
        width: 160,
        height: 120,
        wide: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut size = |name: &str| {
            args.next()
                .and_then(|v| v.parse::<u32>().ok())
                .filter(|v| (1..=4096).contains(v))
                .ok_or_else(|| format!("{name} takes a whole number from 1 to 4096"))
        };
        match arg.as_str() {
            "--width" => o.width = size("--width")?,
            "--height" => o.height = size("--height")?,
            "--wide" => o.wide = true,
            // cargo bench passes --bench to every bench target.
            "--bench" => {}
            other => {
                return Err(format!(
                    "unknown argument `{other}`; allowed: --width W, --height H, --wide"
                ))
            }
        }
    }
    Ok(o)
}

fn main() -> ExitCode {
    let o = match options() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("precision: {e}");
            return ExitCode::from(2);
        }
    };
    let ctx = match Context::new(&ContextOptions::from_env()) {
        Ok(c) => Arc::new(c),
        Err(e) => {
            eprintln!("precision: no Vulkan device: {e}");
            return ExitCode::from(1);
        }
    };
    let mut cases = study::cases();
    if o.wide {
        cases.extend(study::wide_cases());
    }
    println!(
        "{} x {}, one sample per pixel, {}; errors in linear radiance against the f64 reference \
         in the same mode\n",
        o.width,
        o.height,
        ctx.info().name
    );
    println!("| mode | placement | RMSE | p99 | max | > 1 step | non-finite |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    for mode in StudyMode::ALL {
        for case in &cases {
            match study::measure(&ctx, case, mode, o.width, o.height) {
                Ok(e) => println!(
                    "| {} | {} | {:.2e} | {:.2e} | {:.2e} | {:.2}% | {} |",
                    mode.name(),
                    case.label,
                    e.rmse,
                    e.p99,
                    e.max,
                    100.0 * e.over_one_step,
                    e.non_finite
                ),
                Err(e) => println!(
                    "| {} | {} | refused: {} | | | | |",
                    mode.name(),
                    case.label,
                    e.replace(['\n', '|'], " ")
                ),
            }
        }
    }
    let messages = ctx.validation_messages();
    if !messages.is_empty() {
        eprintln!(
            "precision: {} validation message(s):\n{}",
            messages.len(),
            messages.join("\n")
        );
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}
