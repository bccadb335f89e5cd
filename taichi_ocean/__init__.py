"""Ocean physics on Taichi: FFT, wave spectra, the simulated sea surface.

Importing the package does not import Taichi; names are loaded on first use.
"""

_LAZY = {
    "fft2": "taichi_ocean.fft",
    "FFT2": "taichi_ocean.fft",
    "Ocean": "taichi_ocean.ocean",
    "SeaStates": "taichi_ocean.ocean",
    "FlatWater": "taichi_ocean.ocean",
    "OceanConfig": "taichi_ocean.ocean",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'taichi_ocean' has no attribute {name!r}")
