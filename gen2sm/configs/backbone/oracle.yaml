# Test-only exact denoiser of a known mesh (renders it); needs synthetic renders with their true
# viewpoint in the metadata. mesh: "duck", "procedural:<seed>" or a mesh file (OBJ/GLB/PLY).
_target_: gen2sm.backbones.oracle.OracleBackbone
mesh: ???
resolution: 32
render_size: 128
fov: 49.1
lighting: lit
image_size: 256
latent_scale: 0.05
fd_step: 1.0
fd_step_radius: 0.02
tol: 0.25
degradation: 0.0        # > 0: simulated generation error growing with the viewpoint change (a simulation; see the module)
degradation_blur: 2.0
