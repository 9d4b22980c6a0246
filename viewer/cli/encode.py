"""``dynlight encode``: a bake file encoded along time by one of the registered temporal codecs."""

from __future__ import annotations

from pathlib import Path

from viewer import constants
from viewer.cli import options, types
from viewer.errors import UserError

NAME = "encode"
HELP = "encode a bake file along time with a temporal codec (default: the thesis's DCT, K quantized coefficient layers)"

_FLAGS = {"K": "--coeffs", "quantizer": "--quant", "prefilter": "--prefilter"}  # codec option: its flag


def _per_codec(values: dict[str, str]) -> str:
    """'a, b: x; c: y': the codecs grouped by what they take, in the registry's order."""
    groups: dict[str, list[str]] = {}
    for name, value in values.items():
        groups.setdefault(value, []).append(name)
    return "; ".join(f"{', '.join(names)}: {value}" for value, names in groups.items())


def add_arguments(p) -> None:
    from viewer.codec.registry import CODECS, DEFAULT_CODEC, accepted_prefilters, accepted_quantizers

    n = constants.SAMPLES
    p.add_argument("bakefile", type=Path)
    p.add_argument("--codec", default=None,
                   help=f"temporal codec: {', '.join(CODECS)} (default: {DEFAULT_CODEC})")
    p.add_argument("--coeffs", type=types.positive_int, default=None,
                   help="layers kept (K: coefficients, keyframes (a divisor of N) or components, as the codec "
                        f"stores them); default at N = {n}: "
                        + _per_codec({c.name: str(c.options(n)["K"]) for c in CODECS.values()}))
    p.add_argument("--quant", default=None,
                   help="quantizer of the layers, the codec's default first: "
                        + _per_codec({c.name: ", ".join(accepted_quantizers(c)) for c in CODECS.values()}))
    p.add_argument("--prefilter", default=None,
                   help="filter of the layers before they are quantized, the codec's default first: "
                        + _per_codec({c.name: ", ".join(accepted_prefilters(c)) for c in CODECS.values()})
                        + " (blur5: the thesis's 5x5 box, moved onto the layers)")
    p.add_argument("--out", type=Path, required=True, help="encoded file to write (.npz)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args) -> int:
    from viewer.assets import npz_headers, write_npz
    from viewer.bake.bakefile import read_bake
    from viewer.budget import check_memory, format_bytes
    from viewer.codec.codecfile import encode
    from viewer.codec.registry import DEFAULT_CODEC, get_codec
    from viewer.progress import progress_bar

    options.check_out(args.out)
    if args.out.suffix != ".npz":
        raise UserError(f"--out must name a .npz file, got {args.out}")
    codec = get_codec(args.codec or DEFAULT_CODEC)
    given = {"K": args.coeffs, "quantizer": args.quant, "prefilter": args.prefilter}
    headers = npz_headers(args.bakefile, kind="bake file")
    samples = headers.get("samples")
    if samples is not None and len(samples.shape) == 4:  # refuse what cannot fit before reading the bake
        n, h, w = samples.shape[:3]
        codec.check_needs(headers, f"bake file {args.bakefile}")
        opts = codec.options(n, **given)
        flags = " ".join(f"{flag} {opts[key]}" for key, flag in _FLAGS.items() if key in opts)
        check_memory(codec.memory_bytes(n, h, w, opts),
                     f"encoding {args.bakefile} ({n} x {h}x{w}) with --codec {codec.name} {flags}", "lower --coeffs")
    meta, arrays = read_bake(args.bakefile)
    codec.check_needs(arrays, f"bake file {args.bakefile}")
    opts = codec.options(arrays["samples"].shape[0], **given)
    h = arrays["samples"].shape[1]
    with progress_bar(h, "encode", not args.quiet, unit="row") as bar:
        cmeta, carrays = encode(codec.name, meta, arrays, opts, progress=bar.update)
    write_npz(args.out, carrays, cmeta)
    on_disk = Path(args.out).stat().st_size  # compressed
    in_memory = codec.stored_bytes(carrays)  # what a viewer holds, uncompressed
    print(f"encode: wrote {args.out} ({format_bytes(on_disk)} on disk; {codec.name} v{codec.version}, "
          f"{codec.describe(opts)}, N = {cmeta['N']}; {format_bytes(in_memory)} in memory once read, against "
          f"{format_bytes(arrays['samples'].nbytes)} of samples)")
    return 0
