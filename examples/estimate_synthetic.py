"""Estimate the pose of a rendered duck with the exact oracle backbone (runs on a CPU in ~1 min).

    python examples/estimate_synthetic.py

Renders a reference and a query of the textured duck of ``pybullet_data``, estimates the query's
viewpoint with the light preset, and prints the estimate against the truth.
"""

import torch

from gen2sm import Gen2SM, geometry, load_view


def main() -> None:
    torch.set_num_threads(2)
    est = Gen2SM.from_config(
        "light",
        ["backbone=oracle", "backbone.mesh=duck", "backbone.lighting=flat", "n_views=8", "backbone.latent_scale=0.14"],
    )
    renderer = est.backbone.renderer  # renders that match the oracle's settings
    ref_render, query_render = renderer.render(30.0, 20.0), renderer.render(45.0, 150.0)
    reference = load_view(ref_render)
    reference = reference.with_elevation(reference.meta["looked_at_viewpoint"]["elevation"])
    state = est.prepare_reference(reference)
    pose = est.estimate(state, load_view(query_render))
    truth = torch.from_numpy(query_render.pose[:3, :3]) @ torch.from_numpy(ref_render.pose[:3, :3]).T
    print(f"estimate: elevation {pose.elevation:.1f}°, azimuth {pose.azimuth:.1f}° (truth: 45.0°, 130.0°)")
    print(f"rotation error {float(geometry.rotation_error(pose.rotation, truth)):.2f}°, {pose.rows} denoiser rows")


if __name__ == "__main__":
    main()
