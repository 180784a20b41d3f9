"""PLY export of an organised cloud (opens in Open3D, CloudCompare, MeshLab).

Binary little-endian by default (a 720-step cloud is millions of points);
``x y z`` as doubles (micrometres matter at 100 mm), plus the organisation:
``step``, ``theta_deg``, ``weight`` and a ``camera`` index whose names are
listed in header comments.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scanner.cloud import OrganisedCloud

__all__ = ["write_ply"]

_DTYPE = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("weight", "<f4"),
                   ("theta_deg", "<f4"), ("step", "<i4"), ("camera", "u1")])
_PLY_TYPES = {"<f8": "double", "<f4": "float", "<i4": "int", "|u1": "uchar"}


def write_ply(cloud: OrganisedCloud, path: str | Path, which: str = "fused", binary: bool = True) -> Path:
    """Write the fused lines (``which="fused"``) or every camera's lines (``"cameras"``) to ``path``."""
    if which not in ("fused", "cameras"):
        raise ValueError(f"which must be 'fused' or 'cameras', got {which!r}")
    lines = cloud.fused if which == "fused" else cloud.per_camera
    names = sorted({ln.camera for ln in lines})
    index = {n: i for i, n in enumerate(names)}
    rec = np.zeros(sum(len(ln) for ln in lines), _DTYPE)
    i = 0
    for ln in lines:
        k = len(ln)
        if not k:
            continue
        sl = rec[i:i + k]
        sl["x"], sl["y"], sl["z"] = ln.xyz_mm[:, 0], ln.xyz_mm[:, 1], ln.xyz_mm[:, 2]
        sl["weight"], sl["theta_deg"], sl["step"], sl["camera"] = ln.weight, ln.theta_deg, ln.step, index[ln.camera]
        i += k
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              "comment scanhead organised cloud, tool frame, mm"]
    header += [f"comment camera {index[n]} {n}" for n in names]
    header += [f"element vertex {len(rec)}"]
    header += [f"property {_PLY_TYPES[_DTYPE[f].str]} {f}" for f in _DTYPE.names]
    header += ["end_header"]
    path = Path(path)
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        if binary:
            f.write(rec.tobytes())
        else:
            fmt = " ".join(["%.9g"] * 5 + ["%d"] * 2)
            np.savetxt(f, np.column_stack([rec[n].astype(float) for n in _DTYPE.names]), fmt=fmt)
    return path
