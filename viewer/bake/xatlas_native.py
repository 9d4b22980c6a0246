"""xatlas's own C++ API, reached through the symbols of the installed Python binding.

The binding (``xatlas`` 0.0.11) offers only ``Atlas.generate``, which is ``xatlas::ComputeCharts``
(the segmentation and parametrisation: nearly all of the time on a large mesh) followed by
``xatlas::PackCharts``. Its extension module exports the C++ API as well, so this module calls
``ComputeCharts`` once and ``PackCharts`` as often as a density search needs. A pack after
``ComputeCharts`` is exactly the pack of a ``generate`` with the same options: xatlas restores each
chart's parametric UVs before packing, and the packer's random placement starts from a fresh,
fixed-seed generator on every call (xatlas.cpp: ``runAddChartTask`` -> ``restoreTexcoords``,
``pack::Atlas::m_rand``). The structures below mirror xatlas.h at the commit the binding vendors
(f700c77) of the binding's known versions; :func:`available` checks the version and the symbols,
and the atlas falls back to the binding's ``generate`` where either is not as expected.
"""

from __future__ import annotations

import ctypes

import numpy as np

_SYMBOLS = {
    "create": "_ZN6xatlas6CreateEv",
    "destroy": "_ZN6xatlas7DestroyEPNS_5AtlasE",
    "add_mesh": "_ZN6xatlas7AddMeshEPNS_5AtlasERKNS_8MeshDeclEj",
    "compute_charts": "_ZN6xatlas13ComputeChartsEPNS_5AtlasENS_12ChartOptionsE",
    "pack_charts": "_ZN6xatlas10PackChartsEPNS_5AtlasENS_11PackOptionsE",
}
INDEX_UINT32 = 1  # xatlas::IndexFormat::UInt32
KNOWN_VERSIONS = {"0.0.11"}  # bindings whose vendored xatlas.h the structures below match


class _Chart(ctypes.Structure):
    _fields_ = [("faceArray", ctypes.POINTER(ctypes.c_uint32)), ("atlasIndex", ctypes.c_uint32),
                ("faceCount", ctypes.c_uint32), ("type", ctypes.c_int32), ("material", ctypes.c_uint32)]


class _Vertex(ctypes.Structure):
    _fields_ = [("atlasIndex", ctypes.c_int32), ("chartIndex", ctypes.c_int32), ("uv", ctypes.c_float * 2),
                ("xref", ctypes.c_uint32)]


class _Mesh(ctypes.Structure):
    _fields_ = [("chartArray", ctypes.POINTER(_Chart)), ("indexArray", ctypes.POINTER(ctypes.c_uint32)),
                ("vertexArray", ctypes.POINTER(_Vertex)), ("chartCount", ctypes.c_uint32),
                ("indexCount", ctypes.c_uint32), ("vertexCount", ctypes.c_uint32)]


class _Atlas(ctypes.Structure):
    _fields_ = [("image", ctypes.POINTER(ctypes.c_uint32)), ("meshes", ctypes.POINTER(_Mesh)),
                ("utilization", ctypes.POINTER(ctypes.c_float)), ("width", ctypes.c_uint32),
                ("height", ctypes.c_uint32), ("atlasCount", ctypes.c_uint32), ("chartCount", ctypes.c_uint32),
                ("meshCount", ctypes.c_uint32), ("texelsPerUnit", ctypes.c_float)]


class _MeshDecl(ctypes.Structure):
    _fields_ = [("vertexPositionData", ctypes.c_void_p), ("vertexNormalData", ctypes.c_void_p),
                ("vertexUvData", ctypes.c_void_p), ("indexData", ctypes.c_void_p),
                ("faceIgnoreData", ctypes.c_void_p), ("faceMaterialData", ctypes.c_void_p),
                ("faceVertexCount", ctypes.c_void_p), ("vertexCount", ctypes.c_uint32),
                ("vertexPositionStride", ctypes.c_uint32), ("vertexNormalStride", ctypes.c_uint32),
                ("vertexUvStride", ctypes.c_uint32), ("indexCount", ctypes.c_uint32), ("indexOffset", ctypes.c_int32),
                ("faceCount", ctypes.c_uint32), ("indexFormat", ctypes.c_int32), ("epsilon", ctypes.c_float)]


class _ChartOptions(ctypes.Structure):
    _fields_ = [("paramFunc", ctypes.c_void_p), ("maxChartArea", ctypes.c_float),
                ("maxBoundaryLength", ctypes.c_float), ("normalDeviationWeight", ctypes.c_float),
                ("roundnessWeight", ctypes.c_float), ("straightnessWeight", ctypes.c_float),
                ("normalSeamWeight", ctypes.c_float), ("textureSeamWeight", ctypes.c_float),
                ("maxCost", ctypes.c_float), ("maxIterations", ctypes.c_uint32), ("useInputMeshUvs", ctypes.c_bool),
                ("fixWinding", ctypes.c_bool)]


class _PackOptions(ctypes.Structure):
    _fields_ = [("maxChartSize", ctypes.c_uint32), ("padding", ctypes.c_uint32), ("texelsPerUnit", ctypes.c_float),
                ("resolution", ctypes.c_uint32), ("bilinear", ctypes.c_bool), ("blockAlign", ctypes.c_bool),
                ("bruteForce", ctypes.c_bool), ("createImage", ctypes.c_bool), ("rotateChartsToAxis", ctypes.c_bool),
                ("rotateCharts", ctypes.c_bool)]


def _chart_options() -> _ChartOptions:
    """The binding's ``xatlas.ChartOptions()`` (xatlas's defaults), field by field."""
    import xatlas

    o = xatlas.ChartOptions()
    return _ChartOptions(None, o.max_chart_area, o.max_boundary_length, o.normal_deviation_weight,
                         o.roundness_weight, o.straightness_weight, o.normal_seam_weight, o.texture_seam_weight,
                         o.max_cost, o.max_iterations, o.use_input_mesh_uvs, o.fix_winding)


_lib = None


def _library():
    """The binding's extension module as a C library with typed entry points, or None."""
    global _lib
    if _lib is None:
        try:
            import xatlas

            if getattr(xatlas, "__version__", None) not in KNOWN_VERSIONS:
                raise ImportError("another xatlas binding: its structures may differ")
            lib = ctypes.CDLL(xatlas.__file__)
            f = {k: getattr(lib, s) for k, s in _SYMBOLS.items()}
        except (ImportError, OSError, AttributeError):
            _lib = False
            return None
        f["create"].restype, f["create"].argtypes = ctypes.POINTER(_Atlas), []
        f["destroy"].restype, f["destroy"].argtypes = None, [ctypes.POINTER(_Atlas)]
        f["add_mesh"].restype = ctypes.c_int32
        f["add_mesh"].argtypes = [ctypes.POINTER(_Atlas), ctypes.POINTER(_MeshDecl), ctypes.c_uint32]
        f["compute_charts"].restype, f["compute_charts"].argtypes = None, [ctypes.POINTER(_Atlas), _ChartOptions]
        f["pack_charts"].restype, f["pack_charts"].argtypes = None, [ctypes.POINTER(_Atlas), _PackOptions]
        _lib = f
    return _lib or None


def available() -> bool:
    """Whether the installed binding exports the C++ API this module needs."""
    return _library() is not None


class ChartedMesh:
    """One mesh whose xatlas charts are computed once (at construction) and packed on demand.

    positions (V, 3) float32, indices (F, 3) uint32: as ``xatlas.Atlas.add_mesh`` takes them;
    ``max_chart_area``: xatlas's ChartOptions.maxChartArea, in the positions' units squared (0: none);
    ``groups``: (F,) integers, xatlas's face materials: faces of different groups never share a chart.
    """

    def __init__(self, positions: np.ndarray, indices: np.ndarray, max_chart_area: float = 0.0,
                 groups: np.ndarray | None = None):
        lib = _library()
        if lib is None:
            raise RuntimeError("the xatlas binding does not export its C++ API")
        self._lib = lib
        positions = np.ascontiguousarray(positions, dtype=np.float32)
        indices = np.ascontiguousarray(indices, dtype=np.uint32)
        if positions.ndim != 2 or positions.shape[1] != 3 or indices.ndim != 2 or indices.shape[1] != 3:
            raise ValueError("positions must be (V, 3) and indices (F, 3)")
        self.face_count = len(indices)
        self._atlas = lib["create"]()
        decl = _MeshDecl()
        decl.vertexPositionData = positions.ctypes.data
        decl.vertexCount = len(positions)
        decl.vertexPositionStride = 12
        decl.indexData = indices.ctypes.data
        decl.indexCount = indices.size
        decl.indexFormat = INDEX_UINT32
        decl.epsilon = np.float32(1.192092896e-07)
        if groups is not None:  # xatlas's face materials: each group is charted apart, no chart spans two
            groups = np.ascontiguousarray(groups, dtype=np.uint32)
            if groups.shape != (len(indices),):
                raise ValueError("groups must be (F,)")
            decl.faceMaterialData = groups.ctypes.data
        error = lib["add_mesh"](self._atlas, ctypes.byref(decl), 0)  # copies the data
        if error != 0:
            self.close()
            raise RuntimeError(f"xatlas AddMesh failed (error {error})")
        options = _chart_options()
        options.maxChartArea = float(max_chart_area)
        lib["compute_charts"](self._atlas, options)

    def pack(self, texels_per_unit: float, padding: int, bilinear: bool = True):
        """Packs the charts into one atlas (``resolution`` 0) at ``texels_per_unit``.

        Returns (width, height, uvs (V, 2) float32 normalised by width and height as the binding's
        ``atlas[0]`` gives them, indices (F, 3) uint32, charts: list of (Fc,) uint32 face arrays).
        """
        import xatlas

        d = xatlas.PackOptions()  # the binding's defaults for every field not set here
        options = _PackOptions(d.max_chart_size, int(padding), float(texels_per_unit), 0, bool(bilinear),
                               d.blockAlign, d.bruteForce, False, d.rotate_charts_to_axis, d.rotate_charts)
        self._lib["pack_charts"](self._atlas, options)
        a = self._atlas.contents
        if a.meshCount != 1:
            raise RuntimeError("xatlas produced no output mesh")
        mesh = a.meshes[0]
        w, h = int(a.width), int(a.height)
        vertices = np.ctypeslib.as_array(ctypes.cast(mesh.vertexArray, ctypes.POINTER(ctypes.c_uint8)),
                                         shape=(mesh.vertexCount * ctypes.sizeof(_Vertex),))
        raw = vertices.view(np.dtype([("atlas", "<i4"), ("chart", "<i4"), ("uv", "<f4", (2,)), ("xref", "<u4")]))
        # as the binding: uv / width in float32
        uvs = (raw["uv"] / np.array([w, h], dtype=np.float32)).astype(np.float32)
        indices = np.ctypeslib.as_array(mesh.indexArray, shape=(mesh.indexCount,)).reshape(-1, 3).copy()
        charts = []
        for k in range(mesh.chartCount):
            c = mesh.chartArray[k]
            charts.append(np.ctypeslib.as_array(c.faceArray, shape=(c.faceCount,)).copy() if c.faceCount
                          else np.zeros(0, dtype=np.uint32))
        return w, h, uvs, indices, charts

    def close(self) -> None:
        if self._atlas is not None:
            self._lib["destroy"](self._atlas)
            self._atlas = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
