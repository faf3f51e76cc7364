//! The SPIR-V of every shader under `shaders/`, compiled by build.rs and embedded in the binary:
//! `shaders/raster/mesh.frag` is `RASTER_MESH_FRAG`, and so on.

include!(concat!(env!("OUT_DIR"), "/shaders.rs"));

/// The SPIR-V of `path` (under `shaders/`, as `trace/trace.comp`) compiled with exactly `defines`,
/// in the order its `// lampa-variants:` line lists them (build.rs makes every subset); `None` for
/// a variant build.rs did not make.
pub fn variant(path: &str, defines: &[&str]) -> Option<&'static [u32]> {
    VARIANTS
        .iter()
        .find(|(p, d, _)| *p == path && *d == defines)
        .map(|(_, _, words)| *words)
}

#[cfg(test)]
mod tests {
    /// The plan asks for any subset of the trace kernels' macros (plan.rs's trace_variant), so
    /// build.rs must have made each, and each must be its own SPIR-V with less in it than the
    /// kernel with everything.
    #[test]
    fn every_subset_of_the_trace_kernels_variants_is_built() {
        let macros = crate::plan::TRACE_VARIANTS.map(|(_, m)| m);
        for (path, base) in [
            ("trace/trace.comp", super::TRACE_TRACE_COMP),
            ("trace/trace_list.comp", super::TRACE_TRACE_LIST_COMP),
            ("trace/hybrid.comp", super::TRACE_HYBRID_COMP),
        ] {
            assert!(std::ptr::eq(super::variant(path, &[]).unwrap(), base));
            for mask in 1..8u32 {
                let defines: Vec<&str> = (0..3)
                    .filter(|i| mask & (1 << i) != 0)
                    .map(|i| macros[i])
                    .collect();
                let words = super::variant(path, &defines)
                    .unwrap_or_else(|| panic!("no {path} with {defines:?}"));
                assert_eq!(words[0], 0x0723_0203, "SPIR-V magic");
                assert!(words.len() < base.len(), "{path} with {defines:?}");
            }
        }
        assert!(super::variant("raster/mesh.vert", &[]).is_none());
    }
}
