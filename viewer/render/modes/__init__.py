"""Render modes, one module each, registered in MODES by name (see base.py).

Every list of modes is derived here from what each mode class declares (``hotkey``,
``implementations``, ``composite``, ``benchmarked``, ``contact_sheet``), at call time, so a mode
registered later (a plug-in, a test) appears in all of them:

* ``mode_order()``: the number keys 1..9 and the order of reports (``MODE_ORDER``);
* ``shot_modes()``: every name a user may give (``--mode``): each mode, then its implementations;
* ``contact_modes()`` / ``benchmarked_modes()``: the rows of the contact sheet / of `dynlight
  bench`, a mode with implementations as one row per implementation;
* ``compare_candidates()``: the modes a split or difference view may show on either side;
* ``default_mode(bake_keys)``: the mode `view` and `shot` start in without ``--mode``;
* ``encodings_of(names, data)``: the encodings those modes ask for (what `view` prepares ahead).
"""

from viewer.render.modes import compare, cpu_idct, gpu_idct, lerp, pca, shadowmap, sunvis  # noqa: F401 (registration)
from viewer.render.modes.base import MODES, SIGMOID_CURVES, FrameState, RenderMode


def mode_order() -> tuple[str, ...]:
    """The modes with a number key, by key: ('nearest', 'lerp', ..., 'difference')."""
    keyed = [cls for cls in MODES.values() if cls.hotkey is not None]
    return tuple(cls.name for cls in sorted(keyed, key=lambda cls: cls.hotkey))


def _ordered():
    """Every registered mode class: the keyed ones by key, then the others by registration."""
    order = mode_order()
    return [MODES[n] for n in order] + [cls for n, cls in MODES.items() if n not in order]


def _expanded(classes) -> tuple[str, ...]:
    """'gpu-idct' with implementations fast, thesis -> 'gpu-idct/fast', 'gpu-idct/thesis'."""
    return tuple(name for cls in classes
                 for name in ([f"{cls.name}/{i}" for i in cls.implementations] or [cls.name]))


def shot_modes() -> tuple[str, ...]:
    """Every name `--mode` takes: each mode, followed by its 'mode/impl' spellings."""
    return tuple(name for cls in _ordered()
                 for name in (cls.name, *(f"{cls.name}/{i}" for i in cls.implementations)))


def contact_modes() -> tuple[str, ...]:
    """The rows of the contact sheet and of the headless frame-time table."""
    return _expanded(cls for cls in _ordered() if cls.contact_sheet)


def benchmarked_modes() -> tuple[str, ...]:
    """The modes `dynlight bench` times (docs/formats.md's MODE keys of its JSON report)."""
    return _expanded(cls for cls in _ordered() if cls.benchmarked)


def compare_candidates() -> tuple[str, ...]:
    """Modes that may be a side of `split` / `difference` (keyed, not composite), in key order."""
    return tuple(n for n in mode_order() if not MODES[n].composite)


DEFAULT_MODE = "sunvis"  # exact shadows at the phase, the best quality at the least memory, near lerp's frame time
FALLBACK_MODE = "gpu-idct"  # for a bake the sunvis codec cannot encode (made elsewhere, --no-sun-transitions)


def default_mode(bake_keys) -> str:
    """DEFAULT_MODE where the bake holds what its codec needs, else FALLBACK_MODE."""
    from viewer.codec.registry import get_codec

    keys = set(bake_keys)
    return DEFAULT_MODE if all(k in keys for k in get_codec(DEFAULT_MODE).needs) else FALLBACK_MODE


def __getattr__(name):
    if name == "MODE_ORDER":  # computed on each access: a mode registered later is in it
        return mode_order()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["MODES", "MODE_ORDER", "SIGMOID_CURVES", "FrameState", "RenderMode", "mode_order", "shot_modes",
           "contact_modes", "benchmarked_modes", "compare_candidates", "DEFAULT_MODE", "FALLBACK_MODE", "default_mode",
           "encodings_of"]


def encodings_of(names, data) -> list:
    """The distinct encodings ((codec, options) pairs) the modes ``names`` ask ``data`` for, in order.
    A name may be "mode/impl"; a composite mode asks for nothing of its own."""
    out = []
    for name in names:
        cls = MODES.get(name.split("/", 1)[0])
        for need in (cls.encodings(data) if cls is not None else ()):
            if need not in out:
                out.append(need)
    return out
