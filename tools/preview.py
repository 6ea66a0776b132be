"""Renders a rigmo preview PNG off-screen with pyvista: the rest mesh coloured by dominant
bone (as in the RigMo paper's Figure 1), the Gaussian bones as ellipsoids, and the
per-vertex error heat map at the worst frame.

Usage: python tools/preview.py DATA.json OUT.png
DATA.json is what `rigmo convert --preview` writes (writers/preview.rs documents it); the
rigmo binary carries this script and runs it the same way.
"""

import json
import sys


def main(data_path, out_path):
    import matplotlib
    import numpy as np
    import pyvista as pv

    tab20 = matplotlib.colormaps["tab20"]

    pv.OFF_SCREEN = True
    with open(data_path) as f:
        d = json.load(f)
    rest = np.asarray(d["rest"], dtype=float).reshape(-1, 3)
    worst = np.asarray(d["worst_frame_positions"], dtype=float).reshape(-1, 3)
    tris = np.asarray(d["triangles"], dtype=np.int64).reshape(-1, 3)
    if len(tris):
        faces = np.hstack([np.full((len(tris), 1), 3), tris]).ravel()
        mesh = pv.PolyData(rest, faces)
        posed = pv.PolyData(worst, faces)
    else:
        mesh = pv.PolyData(rest)
        posed = pv.PolyData(worst)
    dominant = np.asarray(d["dominant_bone"], dtype=float)
    if len(tris):
        # One colour per face (its first corner's bone): per-vertex categories would be
        # blended across each triangle into stripes.
        mesh.cell_data["dominant bone"] = dominant[tris[:, 0]]
    else:
        mesh["dominant bone"] = dominant
    posed["error x1000/diag"] = np.asarray(d["error"], dtype=float)

    width, height = d["size"]
    p = pv.Plotter(off_screen=True, shape=(1, 3), window_size=(width, height), border=False)
    p.set_background("white")

    p.subplot(0, 0)
    p.add_text("dominant bone", font_size=10, color="black")
    p.add_mesh(mesh, scalars="dominant bone", cmap="tab20", show_scalar_bar=False, smooth_shading=True)

    p.subplot(0, 1)
    p.add_text(f"{len(d['bones'])} Gaussian bones (1 sigma)", font_size=10, color="black")
    p.add_mesh(mesh, color="lightgray", opacity=0.25)
    for k, b in enumerate(d["bones"]):
        sx, sy, sz = (max(v, 1e-9) for v in b["scale"])
        e = pv.ParametricEllipsoid(sx, sy, sz, u_res=16, v_res=16, w_res=8)
        x, y, z, w = b["rotation"]
        r = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = b["center"]
        e = e.transform(m, inplace=False)
        p.add_mesh(e, color=tab20(k % 20)[:3], smooth_shading=True)

    p.subplot(0, 2)
    p.add_text(f"error at worst frame {d['worst_frame']}", font_size=10, color="black")
    p.add_mesh(posed, scalars="error x1000/diag", cmap="inferno", smooth_shading=True,
               scalar_bar_args={"title": "error x1000/diag", "color": "black", "fmt": "%.3g", "n_labels": 3})

    # Look along the rest pose's thinnest bounding-box axis, at its broadest side; keep the
    # stage's up axis (Y) up unless that is the view axis.
    extent = rest.max(axis=0) - rest.min(axis=0)
    axis = int(np.argmin(extent))
    view = np.zeros(3)
    view[axis] = 1.0
    view += 0.25  # a little from above and the side, so depth reads
    up = (0.0, 1.0, 0.0) if axis != 1 else (0.0, 0.0, 1.0)
    p.link_views()
    p.view_vector(view, viewup=up)
    p.screenshot(out_path)
    p.close()


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    try:
        import pyvista  # noqa: F401
    except ImportError:
        sys.exit("rigmo previews need pyvista: python3 -m pip install -r tools/requirements.txt")
    main(sys.argv[1], sys.argv[2])
