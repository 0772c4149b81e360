"""generator=backbone: the official generations bit for bit, other layouts, identity, the generator interface."""

import pytest
import torch
from _toy import ToyBackbone, toy_view

from gen2sm import geometry
from gen2sm.generators import BackboneGenerator, GeneratorOutput
from gen2sm.generators.layouts import LAYOUTS, layout, sv3d_orbit, zero123plus_viewpoints
from gen2sm.scores import TwoSideScore


def test_layouts_known_answers():
    el, az = zero123plus_viewpoints("v1.1")
    assert el.tolist() == [30.0, -20.0, 30.0, -20.0, 30.0, -20.0] and az.tolist() == [30.0, 90.0, 150.0, 210.0, 270.0, 330.0]
    el, az = zero123plus_viewpoints("v1.2")
    assert el.tolist() == [20.0, -10.0, 20.0, -10.0, 20.0, -10.0] and az.tolist() == [30.0, 90.0, 150.0, 210.0, 270.0, 330.0]
    el, az = sv3d_orbit(12.5)
    assert el.numel() == 21 and bool((el == 12.5).all())
    assert az[-1] == 0.0 and abs(float(az[0]) - 360.0 / 21) < 1e-12 and abs(float(az[19]) - 20 * 360.0 / 21) < 1e-12
    assert torch.equal(layout("fibonacci", 30.0, 64)[0], geometry.fibonacci_viewpoints(64)[0])
    assert torch.equal(layout("sv3d_orbit", 30.0)[0], torch.full((21,), 30.0, dtype=torch.float64))
    with pytest.raises(ValueError, match="version must be one of"):
        zero123plus_viewpoints("v2")
    with pytest.raises(ValueError, match="one elevation or one per frame"):
        sv3d_orbit([10.0, 20.0])
    with pytest.raises(ValueError, match="layout must be one of"):
        BackboneGenerator(layout="spiral")
    assert set(LAYOUTS) == {"fibonacci", "zero123plus_v1.1", "zero123plus_v1.2", "sv3d_orbit"}


def test_the_default_generations_are_the_official_ones_bit_for_bit():
    # what the two-side score did before the generator role: generate_at at the Fibonacci viewpoints,
    # one generator seeded with the score's seed, from the generation thumbnail
    from gen2sm.backbones.zero123 import Zero123Backbone

    bb = Zero123Backbone.random()
    ref = toy_view(30.0, 0.0)  # load_view: 256 px
    gen = {"steps": 2, "guidance": 3.0, "eta": 1.0, "batch_size": 32}
    el, az = geometry.fibonacci_viewpoints(3)
    cond = bb.encode(ref.generation_image[None], [ref.meta])
    before = bb.generate_at(cond, 30.0, el, az, generator=torch.Generator().manual_seed(7), **gen)
    out = BackboneGenerator(n_views=3, generation=gen, seed=7).generate(bb, ref, 30.0)
    assert torch.equal(out.images, before.images.float())
    assert torch.equal(out.elevation, el) and torch.equal(out.azimuth, az)
    # the score's default generator is seeded by the score's seed
    assert TwoSideScore(seed=7).generator.identity() == BackboneGenerator(seed=7).identity()


def test_another_layout_generates_at_its_viewpoints_and_changes_the_identity():
    bb = ToyBackbone()
    score = TwoSideScore(generator=BackboneGenerator(layout="zero123plus_v1.2"), n_samples=1)
    state = score.prepare_reference(bb, toy_view(30.0, 0.0), 30.0)
    el, az = zero123plus_viewpoints("v1.2")
    assert state.n_views == 6 and [v["elevation"] for v in state.viewpoints()] == el.tolist()
    assert state.generator["layout"] == "zero123plus_v1.2" and "n_views" not in state.generator
    assert BackboneGenerator(n_views=8).identity() != BackboneGenerator(n_views=9).identity()
    assert BackboneGenerator(band=(-90, 90)).identity()["band"] == [-90.0, 90.0]
    assert BackboneGenerator().license_with(bb) == bb.capabilities.license


def test_generator_output_checks_its_fields():
    img = torch.zeros(2, 3, 8, 8)
    out = GeneratorOutput(img, [10.0, 20.0], [-30.0, 370.0], [{}, {}])
    assert out.azimuth.tolist() == [330.0, 10.0] and len(out) == 2
    assert out.viewpoints() == [{"elevation": 10.0, "azimuth": 330.0}, {"elevation": 20.0, "azimuth": 10.0}]
    with pytest.raises(ValueError, match="no intermediate views"):
        GeneratorOutput(img[:0], [], [], [])
    with pytest.raises(ValueError, match="N elevations"):
        GeneratorOutput(img, [10.0], [0.0], [{}])
    with pytest.raises(ValueError, match="one meta dict per view"):
        GeneratorOutput(img, [10.0, 20.0], [0.0, 1.0], [{}])
    with pytest.raises(ValueError, match="within \\[-90, 90\\]"):
        GeneratorOutput(img, [10.0, 100.0], [0.0, 1.0], [{}, {}])
    with pytest.raises(ValueError, match="must be a gen2sm.generators.Generator"):
        TwoSideScore(generator="backbone")
