"""The benchmark's mode sets, in one place: what runs, what the targets compare, what is slow."""

from viewer.render.modes import benchmarked_modes

# the modes timed, in the order they run (the resident-memory column follows this order)
BENCH_MODES = benchmarked_modes()  # the registry's modes that declare `benchmarked`, in key order
DYNAMIC_MODES = ("cpu-idct", "gpu-idct/fast")  # the modes that rebuild the light every frame
SLOW_MODES = ("gpu-idct/thesis",)  # a few frames only: seconds per frame on a software rasterizer
SLOWEST_MODE, FAST_GPU_MODE = "gpu-idct/thesis", "gpu-idct/fast"
GEOMETRY = "geometry"  # polygon scaling's reference: the mesh drawn with its albedo alone (shaders/unlit.glsl)
