"""Test-session setup: Taichi on the CPU unless AP_ARCH says otherwise, initialised once."""

import os

os.environ.setdefault("AP_ARCH", "cpu")
os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
