"""A settled scene is at rest: what the camera sees is where the robot finds it.

Round bodies lying on their side (cylinders, mugs) rolled on a table without rolling resistance for more than 10 s
at up to 7 cm/s, so a trial's frame showed the object where it no longer was when the fingers arrived; the trials
counted that as the planner's `collision` though the robot never touched it."""

import numpy as np
import pytest

from sim_harness.catalogue import object_set
from sim_harness.objects import ObjectLoader
from sim_harness.physics import Physics
from sim_harness.scene import build_scene
from sim_harness.trial_scenes import draw_trial_scene

ROUND = [s for s in object_set("adversarial")
         if s.object_id.split("/")[1].rsplit("_", 1)[0] in ("mug", "lying_cylinder")]
TRIAL_S = 2.0  # from the frame to the fingers closing, longer than a trial's approach and descent


@pytest.mark.parametrize("layout", ["table", "bin"])
def test_round_bodies_lying_on_their_side_stay_where_the_frame_saw_them(layout):
    moved = []
    with Physics() as physics:
        loader = ObjectLoader()
        for index, spec in enumerate(ROUND):
            seed = [0, 350, index]
            scene = build_scene(physics, loader, [spec], np.random.default_rng(seed),
                                layout=draw_trial_scene(layout, seed).layout)
            body = scene.objects[0].body
            before = np.array(physics.pose(body).position)
            physics.step(physics.seconds_to_steps(TRIAL_S))
            moved.append(float(np.linalg.norm(np.array(physics.pose(body).position) - before)))
    assert len(moved) == 16
    assert max(moved) < 0.002, [f"{s.object_id}: {m * 1000:.0f} mm" for s, m in zip(ROUND, moved, strict=True)
                               if m >= 0.002]
