"""Authors a UsdSkel asset with OpenUSD's own Python bindings (PyPI usd-core).

rigmo's Rust side computes every number; this module only moves them into USD schema
objects, so the scene layout lives in one place (writers/usd.rs documents it).
"""

import array

from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdUtils, Vt


def _floats(data):
    values = array.array("f")
    values.frombytes(data)
    return values


def _ints(data):
    values = array.array("i")
    values.frombytes(data)
    return values


def _vec3f(data):
    return Vt.Vec3fArray.FromBuffer(_floats(data))


def _matrices(flat):
    # flat: row-major 4x4 doubles per joint, USD's row-vector convention.
    return Vt.Matrix4dArray([Gf.Matrix4d(*flat[i:i + 16]) for i in range(0, len(flat), 16)])


def author(path, scene):
    """Writes `scene` (a dict built by writers/usd.rs) to `path` (.usda or .usdc)."""
    stage = Usd.Stage.CreateNew(path)
    if stage is None:
        raise RuntimeError("OpenUSD could not create the layer")
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if scene["up_axis"] == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, scene["meters_per_unit"])
    frames = scene["frames"]
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(frames - 1, 0))
    stage.SetTimeCodesPerSecond(scene["fps"])
    stage.SetFramesPerSecond(scene["fps"])
    stage.GetRootLayer().customLayerData = {"generator": scene["generator"]}

    root_path = Sdf.Path("/" + scene["root_name"])
    root = UsdSkel.Root.Define(stage, root_path)
    stage.SetDefaultPrim(root.GetPrim())

    joints = Vt.TokenArray(scene["joints"])
    skel = UsdSkel.Skeleton.Define(stage, root_path.AppendChild("Skeleton"))
    skel.CreateJointsAttr(joints)
    skel.CreateBindTransformsAttr(_matrices(scene["bind"]))
    skel.CreateRestTransformsAttr(_matrices(scene["rest"]))

    anim = UsdSkel.Animation.Define(stage, skel.GetPath().AppendChild("Animation"))
    anim.CreateJointsAttr(joints)
    joint_count = len(scene["joints"])
    scales = anim.CreateScalesAttr()
    if "scales" not in scene:
        scales.Set(Vt.Vec3hArray([Gf.Vec3h(1.0, 1.0, 1.0)] * joint_count))
    s_all = _floats(scene["scales"]) if "scales" in scene else None
    translations = anim.CreateTranslationsAttr()
    rotations = anim.CreateRotationsAttr()
    t_all = _floats(scene["translations"])
    r_all = _floats(scene["rotations"])
    for t in range(frames):
        base = t * joint_count
        translations.Set(
            Vt.Vec3fArray([Gf.Vec3f(*t_all[3 * j:3 * j + 3]) for j in range(base, base + joint_count)]),
            Usd.TimeCode(t),
        )
        # Stored as (x, y, z, w); Gf.Quatf takes the real part first.
        rotations.Set(
            Vt.QuatfArray([Gf.Quatf(r_all[4 * j + 3], r_all[4 * j], r_all[4 * j + 1], r_all[4 * j + 2])
                           for j in range(base, base + joint_count)]),
            Usd.TimeCode(t),
        )
        if s_all is not None:
            # Every value is a float16 already, so half3 holds it exactly.
            scales.Set(
                Vt.Vec3hArray([Gf.Vec3h(*s_all[3 * j:3 * j + 3]) for j in range(base, base + joint_count)]),
                Usd.TimeCode(t),
            )
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    mesh = UsdGeom.Mesh.Define(stage, root_path.AppendChild(scene["mesh_name"]))
    points = _vec3f(scene["points"])
    mesh.CreatePointsAttr(points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * (len(scene["indices"]) // 12)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(_ints(scene["indices"])))
    mesh.CreateNormalsAttr(_vec3f(scene["normals"]))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(points))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    influences = scene["influences"]
    binding.CreateJointIndicesPrimvar(False, influences).Set(Vt.IntArray(_ints(scene["joint_indices"])))
    binding.CreateJointWeightsPrimvar(False, influences).Set(Vt.FloatArray(_floats(scene["joint_weights"])))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    stage.GetRootLayer().Save()


def package_usdz(layer_path, usdz_path):
    """Packs a single-layer asset into a .usdz archive."""
    if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(layer_path), usdz_path):
        raise RuntimeError("OpenUSD could not write the .usdz package")
