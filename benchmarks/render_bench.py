"""Speed and peak memory of the ground-truth renderers at three image sizes, against a bare Open3D ray cast.

    python -m benchmarks.render_bench            # the table; JSON in benchmarks/results/render.json
    python -m benchmarks.render_bench job KIND W H REPEATS   # one job in this process (used by the table)

Each size runs in a fresh process so that its peak resident memory is its own. The scene is the
``photo`` dataset's (a plate with holes on a textured table among eight ArUco markers, rendered with
4x4 adaptive supersampling, blur, sensor noise, vignetting and gamma as ``asbuilt synth photo`` does);
``depth`` renders the same view as an RGB-D depth frame with the stereo noise model. The peer is
Open3D's ``RaycastingScene.cast_rays`` of one ray per pixel on the same meshes: the floor any
ray-cast renderer pays, without shading, shadows, supersampling, markers or truth maps.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

from benchmarks.common import print_table, run_job, write_results

SIZES = [(1152, 864), (1824, 1368), (2592, 1944)]  # 1.0, 2.5 and 5.0 MP
KINDS = ["photo", "depth"]


def _job(kind: str, width: int, height: int, repeats: int) -> dict[str, float]:
    import numpy as np
    import open3d as o3d

    from asbuilt.synth import DepthNoise, SensorNoise, render_depth, render_photo
    from asbuilt.synth.datasets import photo_gauging_scene

    scene, camera, _ = photo_gauging_scene(seed=3, size=(width, height))
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        if kind == "photo":
            render_photo(scene, camera, supersample=4, blur_sigma_px=0.5, noise=SensorNoise(3000.0, 4.0),
                         vignetting=0.3, gamma=2.2, rng=i)
        else:
            render_depth(scene, camera, noise=DepthNoise(), color=False, rng=i)
        times.append(time.perf_counter() - start)

    # the peer: one Open3D ray per pixel against the same triangles (object meshes; the table is analytic here)
    raycast = o3d.t.geometry.RaycastingScene()
    for obj in scene.objects:
        vertices = obj.world_from_object.apply(obj.mesh.vertices_mm)
        raycast.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                              o3d.core.Tensor(np.asarray(obj.mesh.faces, np.uint32)))
    ys, xs = np.mgrid[0:height, 0:width]
    origins, directions = camera.rays_world(np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float64))
    rays = o3d.core.Tensor(np.hstack([np.broadcast_to(origins, directions.shape), directions]).astype(np.float32))
    peer = []
    for _ in range(repeats):
        start = time.perf_counter()
        raycast.cast_rays(rays)
        peer.append(time.perf_counter() - start)
    return {"seconds": statistics.median(times), "peer_seconds": statistics.median(peer)}


def main() -> None:
    rows = []
    for kind in KINDS:
        for width, height in SIZES:
            repeats = 3
            result = run_job("benchmarks.render_bench", ["job", kind, str(width), str(height), str(repeats)])
            megapixels = width * height / 1e6
            rows.append({
                "kind": kind, "size": f"{width}x{height}", "megapixels": round(megapixels, 2),
                "median_s": result["seconds"], "s_per_mp": result["seconds"] / megapixels,
                "open3d_cast_s": result["peer_seconds"], "ratio_to_open3d": result["seconds"] / result["peer_seconds"],
                "peak_rss_mb": result["peak_rss_mb"], "repeats": repeats,
            })
    five_mp = [r for r in rows if r["size"] == "2592x1944"]
    summary = {
        "photo_5mp_s": next(r["median_s"] for r in five_mp if r["kind"] == "photo"),
        "photo_5mp_peak_rss_mb": next(r["peak_rss_mb"] for r in five_mp if r["kind"] == "photo"),
        "depth_5mp_s": next(r["median_s"] for r in five_mp if r["kind"] == "depth"),
        "growth_s_per_mp": {k: [round(r["s_per_mp"], 3) for r in rows if r["kind"] == k] for k in KINDS},
    }
    path = write_results("render", rows, summary=summary)
    columns = ["kind", "size", "median_s", "s_per_mp", "open3d_cast_s", "ratio_to_open3d", "peak_rss_mb"]
    print_table("synthetic renders (median of 3; peak RSS of a fresh process per size)", rows, columns)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "job":
        print(json.dumps(_job(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]))))
    else:
        main()
