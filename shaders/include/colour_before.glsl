// The colour target again, read-only: what a kernel that adds to the target (hybrid mode's, after
// the raster pass's colours; a later one of a frame's light groups, after the groups before it)
// reads there, while colour_target (binding 7) is declared write-only. The same pixels, so the
// same image; the reason is the validation layer. Synchronisation validation takes every access
// through a binding the shader may write as a write, and it does not report a write after a
// write of the same kind between two dispatches' bound descriptors (Vulkan-ValidationLayers
// v1.3.239, synchronization_validation.cpp's SupressedBoundDescriptorWAW). So with one binding
// read and written, a missing barrier between two light groups' dispatches went unreported;
// through this one the later dispatch's read is a read after the earlier one's write, which it
// reports (tests/it/stability_traced.rs's light groups). Every load of a pixel here comes before
// the invocation's store of the same pixel, which uses the loaded value.
#ifndef LAMPA_COLOUR_BEFORE_GLSL
#define LAMPA_COLOUR_BEFORE_GLSL
layout(set = 0, binding = 11, rgba32f) readonly uniform image2D colour_before;
#endif
