//! lampa's integration tests, in one binary: one process opens one validated device for every GPU
//! test (lavapipe and the Khronos layer take about a second to start), and links lampa once.
//! Each module is one concern; `common` holds the shared device and the reference helpers.

mod common;
mod gl;

mod animation;
mod bad_input;
mod bvh_traversal;
mod cli;
mod colour_target;
mod culling;
mod exercise_scenes;
mod faults;
mod fuzz_replay;
mod gpu_foundation;
mod hybrid;
mod interrupted;
mod library;
mod lighting_model;
mod models;
mod opengl_fixed_function;
mod output_faults;
mod passes;
mod precision;
mod raytrace;
mod replan;
mod stability_traced;
mod streaming;
mod trace_glsl;
mod valid_input_limits;
mod view;
