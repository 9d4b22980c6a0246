"""Every tunable number of the pipeline, with its unit and typical value.

One fact, one place: other modules import from here instead of repeating numbers.
"""

# --- Sun path (docs/formats.md) -----------------------------------------------------
SUN_YAW_DEG = 30.0  # degrees; rotation of the sun's arc about +z. The `thesis` preset uses 0.
SAMPLES = 128  # sun positions baked over one cycle (the thesis: 128)
CYCLE_S = 64.0  # seconds for one cycle in the viewer (500 ms per sample, as in the thesis)

# --- Bake -------------------------------------------------------------------------------
RESOLUTION = 1024  # texels; the atlas is RESOLUTION x RESOLUTION (the thesis: 1024)
ATLAS_PADDING = 1  # texels xatlas keeps free around each chart's bilinear footprint (the texels a
#                    bilinear fetch on the chart reads), so footprints are 2 texels apart and a fetch
#                    never reads another chart after dilation; the blur runs within charts
SHADOW_RAYS = 8  # jittered shadow rays per texel and sample; 4..16. Anti-aliases shadow edges:
#                  8 gives 9 grey levels across an edge. Cost is linear in it.
SKY_RAYS = 64  # cosine-weighted hemisphere rays per texel for the sky term, traced once per bake
RAY_OFFSET_REL = 1e-4  # origin offset along the normal, as a fraction of the scene's diagonal
#                        (1.5 mm for thesis-room); against self-shadowing ("shadow acne")
JITTER_SEED = 20160101  # fixed seed: the same arguments give identical bytes

# --- Sun-visibility transitions (viewer/bake/transitions.py) -----------------------------
SUN_TRANSITIONS = True  # the bake searches the phases where each texel's sun visibility changes
SUNVIS_BISECTION_STEPS = 7  # shadow rays per point switch: its phase is known within 2^-(7+1) = 1/256 of
#                             a sample interval. Measured (thesis-room 256^2, 128 samples; 3/5/7/9 steps):
#                             mean error between samples 0.0017/0.0011/0.0010/0.0010 points, the most
#                             4/1/1/1, transitions 81k/63k/50k/49k (docs/sunvis_stats.py steps)
SUNVIS_RAMP_TOLERANCE = 1.0  # points (1/M of V_sun): the most a ramp may differ from its switches'
#                              staircase before it is split (evenly spaced switches: 0.5). On thesis-room
#                              512^2: 0.75/1/1.5/2 points give 1.6x/1x/0.77x/0.75x the ramps for
#                              0.65x/1x/1.17x/1.2x the squared error against the staircase

# --- Bounce light (viewer/bake/bounce.py) ------------------------------------------------
BOUNCES = 3  # diffuse bounces baked by default (0: direct light only, today's bake byte for byte)
BOUNCES_MAX = 64
SKY_STRENGTH = 1.0  # multiplier of the sky term (0: the sun alone)
BOUNCE_COEFFS = 32  # K_B, DCT coefficient layers of the direct light the bounces run on
BOUNCE_BLUR = 5  # texels, the chart-aware box that denoises the indirect light, applied
BOUNCE_BLUR_PASSES = 2  # times (a 9-texel tent). Measured on thesis-room at 512^2, RMS difference of two
#                         seeds' bounce light: 8.8 % unfiltered, 1.9 % one box, 1.2 % a 9-texel box
BACKFACE_INVALID = 0.25  # a texel with more of its gather rays on back faces is inside geometry
SEGMENT_OWN_CHART_PASSES = 4  # faces of its own chart a segment just above a chart may pass through
#                               (a chord dipping under a convex bend, and its double-sided back copy)
#                               before the rest of it counts as unblocked; a wall is another chart
STRADDLE_WINDOW = 2  # texels: a gather hit on a texel that straddles a wall takes its light from the
#                      nearest texel it sees within this radius (a (2r+1)^2 window): a wall thinner than
#                      a texel leaves a clean texel on each side within 1, one up to 2 texels thick within 2
EMISSION_SCALE = 1.0  # multiplier of the scene's emission (--emission-scale; 1: the file's own values)
EMISSION_LIGHT_SAMPLES = 16  # S, next-event-estimation samples per texel toward the emitters, combined
#                              with the gather's hits by MIS (viewer/bake/emission.py); 0: the gather alone.
#                              Cornell box, its own light, two seeds' G_emit: 141 % RMS with the gather
#                              alone, 19 / 12 / 7 % with S = 8 / 16 / 32 (256^2); at 1024^2 S = 16 cost 7 %
#                              of the bake, S = 32 13 %
EMISSION_NEAR_TEXELS = 2.0  # texel sizes (receiver's + emitter's): the light samples' MIS weight is tapered by
#                             q^2 / (q^2 + this^2), q = distance / sizes, leaving the near field to the gather.
#                             Furnace (E0 exact), mean error at 64^2 / 128^2: 0: -1.7 / -0.8 %, 1: -0.3 / +0.0 %,
#                             2: -0.0 / +0.15 % (95th percentile 3 %), 4: +0.05 / +0.15 % with more noise
GATHER_BLOCK = 32768  # rays; the gather traces and maps its hits this many at a time (one Embree call and
#                       one compiled loop a block: kernels.gather_block). Measured on thesis-room, one
#                       process: 8k-128k alike within the noise (75-78 % of the time inside Embree); with
#                       numpy's passes it was 8k-32k alike, 64k and more 1.5-2x slower

# --- Lighting model (linear light; 1.0 is the brightest storable value) -----------------
# L(texel, p) = SUN_RGB * max(N . toward_sun(p), 0) * visibility
#             + SKY_RGB * sky_visibility * sky_scale(p)
# The maxima add up to < 1, so nothing clips before encoding.
SUN_RGB = (0.78, 0.74, 0.66)  # linear radiance factor of the sun at normal incidence
SKY_RGB = (0.15, 0.19, 0.27)  # linear sky light on an unoccluded upward texel at noon
SKY_NIGHT_FRACTION = 0.35  # sky_scale at the horizon (sunrise, sunset) relative to noon

# --- Storage encoding of `samples` ------------------------------------------------------
SAMPLE_ENCODING = "srgb8"  # uint8 = round(255 * sRGB_OETF(clip(L, 0, 1))), IEC 61966-2-1 curve

# --- Files ------------------------------------------------------------------------------
BAKE_ALGORITHM = 9  # bump whenever the bake's output changes for the same inputs (cache key); 8: the fill of
#                    texels inside geometry ties to the first texel in atlas order (bounce.fill_from_chart);
#                    9: the gather's ray directions by a compiled loop, not a BLAS product (last-bit changes)
BAKE_FORMAT = "dynlight-bake"
BAKE_VERSION = 1
CACHE_ENV = "DYNLIGHT_CACHE_DIR"  # overrides the cache directory
NPZ_COMPRESSLEVEL = 1  # zlib level for npz entries: 1 is ~5x faster than 6, files ~10% larger

# --- Quality report (viewer/quality.py) ----------------------------------------------------
RINGING_CODES = 4  # 8-bit sRGB codes: a rebuilt value further than this outside the range of the two
#                    truth samples around its phase counts as ringing (the quality report's threshold). Well
#                    above 8-bit rounding (half a code); a truncated cosine series overshoots a step
#                    by ~9 % of it (Gibbs), 9+ codes for a sun-to-shadow step of 100 codes or more

# --- Viewer -----------------------------------------------------------------------------
COEFFS = 32  # K, DCT coefficients kept (the thesis: 32)
QUANTIZER = "affine8"  # the viewer's default quantizer (the thesis preset: "thesis")
PCA_TILES = 32  # the PCA codec's tiles per atlas side (32 x 32 texels at 1024^2), each with its own basis
SUNVIS_TILES = 64  # the sunvis codec's tiles per side for its bounce light: a tile holds about as many charts
#                    whatever the atlas size, and zdm2's 10,776 charts (about 10 a tile at 32) need smaller ones:
#                    K = 4 at 512^2 gave 34.3 dB between samples with 32 tiles, 45.1 dB with 64 (+3.9 MiB of
#                    tables at 1024^2); more layers at 32 tiles did not reach it (K = 12: 45.6 dB at 54 MiB)
WINDOW_SIZE = (1280, 720)  # pixels
FOV_DEG = 50.0  # vertical field of view
NEAR_M, FAR_M = 0.05, 200.0  # clip planes, metres
BACKGROUND_RGB = (0.55, 0.63, 0.74)  # clear colour (sRGB), a hazy sky
EXPOSURE = 1.0  # linear multiplier before the sRGB encoding of the frame
SHADOW_TEX_SZ = 2048  # texels per side of the shadow map
PCF_RADIUS = 2  # PCF taps = (2 r + 1)^2 = 25, each a hardware 2x2 comparison: as wide as the 5x5 blur
BLUR_RADIUS = 2  # the thesis's 5x5 box
SPEED_STEPS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)  # cycle-speed multipliers for +/-
SCRUB_SAMPLES = 0.25  # Left/Right move the phase by this many sample intervals
DIFF_GAIN = 8.0  # amplification of the difference view
