"""dynlight: lightmaps for a light that moves along a fixed, looping path.

Pipeline: scene -> bake (one lightmap per sun sample) -> encode (a temporal codec) -> view.
docs/formats.md states the files and the command line as a contract; docs/ is the manual.

Layers, from the bottom; a module imports only from layers below its own (enforced by import-linter,
``[tool.importlinter]`` in pyproject.toml, run by .ci/run and tests/test_layers.py):

1. core facts: ``constants``, ``errors``; then ``color``, ``threads``, ``progress``, ``budget``,
   ``dilate``, ``resources`` (numbers, errors, small numeric helpers; nothing of the domain);
2. ``light``: the lights and the lighting model (the sun on its path, the sky); every reader of a
   bake takes its light from the file through it;
3. ``signal``: the representations of a texel's light over the cycle that the bake and the codecs
   share (the DCT basis along time, the sun-visibility transitions as stored and evaluated);
4. ``assets``: the file container (npz + JSON meta, atomic deterministic writes, no unpickling);
5. ``scene``: scene formats, one module each in a registry, built-in scenes, textures;
6. ``bake``: atlas, texel G-buffer, ray tracing, bounce light, the transition search, and the
   bake file's format (``bake/bakefile.py``); GL-free;
7. ``codec``: the temporal codecs in a registry, their files (``codec/codecfile.py``); GL-free;
8. ``cache``: bakes and encodings cached by content;
9. ``pipeline``, ``quality``: load or bake, encode, what the viewer shows; the quality report;
10. ``render``: GL only: the renderer, one module per render mode in a registry;
11. ``contact`` and ``framelog``, then ``headless`` and ``hud``: contact sheets, the frame log, offscreen
    frames, the HUD;
12. ``app`` and ``bench``: the window's loop; the benchmarks;
13. ``cli``: the command line, then ``__main__``.
"""

__version__ = "0.1.0"
