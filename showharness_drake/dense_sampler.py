"""DenseSampler: the harness system that samples the station at a fixed rate
for the dense record (data/dense.py), off unless `--record-rate` asks.

A periodic publish event reads every arm's measured tool pose, joint
positions and finger width and renders every camera, so images are drawn
only at the sampled stamps (a decision at the same instant reuses the
render: nothing changes the state between the two). It only reads: the
episode runs exactly as it does without it.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from showharness_drake.agent.decision import image_to_rgb, pose_vector
from showharness_drake.data.dense import ArmSample
from showharness_drake.station import ports


class DenseSampler(LeafSystem):
    def __init__(self, arms: dict[str, int], cameras: list[str], rate: float, sink):
        """`arms`: arm name -> joint count; `sink(time, {arm: ArmSample}, frames)`."""
        super().__init__()
        self._sink = sink
        self._arms = {}
        for arm, joints in arms.items():
            p = lambda signal, arm=arm: ports.arm_port(arm, signal)
            self._arms[arm] = (joints, self.DeclareAbstractInputPort(
                p("ee_pose_measured"), AbstractValue.Make(RigidTransform())),
                self.DeclareVectorInputPort(p("joint_state_measured"), 2 * joints),
                self.DeclareVectorInputPort(p("gripper_width_measured"), 1))
        self._images = {c: self.DeclareAbstractInputPort(
            ports.camera_port(c), AbstractValue.Make(ImageRgba8U())) for c in cameras}
        self.DeclarePeriodicPublishEvent(1.0 / rate, 0.0, self._sample)

    def _sample(self, context):
        arms = {arm: ArmSample(pose_vector(pose.Eval(context)),
                               tuple(float(q) for q in joints.Eval(context)[:n]),
                               float(width.Eval(context)[0]))
                for arm, (n, pose, joints, width) in self._arms.items()}
        frames = {c: image_to_rgb(port.Eval(context)) for c, port in self._images.items()}
        self._sink(context.get_time(), arms, frames)
        return EventStatus.Succeeded()


def add_dense_sampler(builder, station, arms: dict[str, int], cameras: list[str], rate: float,
                      sink) -> DenseSampler:
    """Add a DenseSampler to the harness diagram, wired to `station`'s measured outputs."""
    sampler = builder.AddNamedSystem("dense_sampler", DenseSampler(arms, cameras, rate, sink))
    for arm in arms:
        for signal in ("ee_pose_measured", "joint_state_measured", "gripper_width_measured"):
            builder.Connect(station.GetOutputPort(ports.arm_port(arm, signal)),
                            sampler.GetInputPort(ports.arm_port(arm, signal)))
    for camera in cameras:
        builder.Connect(station.GetOutputPort(ports.camera_port(camera)),
                        sampler.GetInputPort(ports.camera_port(camera)))
    return sampler
