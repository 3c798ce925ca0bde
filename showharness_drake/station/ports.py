"""The station port contract, written down once.

A simulated station and a hardware station expose the same ports, so the
harness diagram cannot tell them apart. `check_station_ports` holds any
station to this list; a hardware station must not expose privileged ports.
"""

from __future__ import annotations

# Per arm: `<arm>.<signal>`.
ARM_INPUTS = {
    "ee_pose_command": "RigidTransform (abstract): tool-frame setpoint in the world",
    "gripper_command": "vector[1]: desired finger opening width (m)",
}
ARM_OUTPUTS = {
    "ee_pose_measured": "RigidTransform (abstract): measured tool-frame pose in the world",
    "joint_state_measured": "vector[2n]: arm joint positions then velocities",
    "gripper_width_measured": "vector[1]: measured finger opening width (m)",
    "wrench_estimated": "vector[6]: external wrench at the tool frame [torque; force] in the "
                        "world, a contact proxy",
}
# Per camera: `<camera>.<signal>`.
CAMERA_OUTPUTS = {
    "rgb_image": "ImageRgba8U (abstract): the colour frame",
}
# Only for a camera whose config says `depth: true` (the harness sets it for
# the views a policy reads depth from, episode.py): off, nothing renders it.
DEPTH_OUTPUTS = {
    "depth_image": "ImageDepth32F (abstract): metres along the optical axis; inf past the "
                   "far depth range, 0 nearer than the near one",
}
# Simulation only. Only the oracle policy and task success checks may read them.
PRIVILEGED_OUTPUTS = {
    "body_poses": "list of RigidTransform, indexed by the plant's BodyIndex",
    "body_spatial_velocities": "list of SpatialVelocity, indexed by BodyIndex",
    "contact_results": "ContactResults",
    "query_object": "QueryObject of the SceneGraph",
}


def arm_port(arm: str, signal: str) -> str:
    return f"{arm}.{signal}"


def camera_port(camera: str, signal: str = "rgb_image") -> str:
    return f"{camera}.{signal}"


def expected_ports(arms: list[str], cameras: list[str], privileged: bool,
                   depth_cameras: list[str] = ()) -> tuple[set, set]:
    inputs = {arm_port(a, s) for a in arms for s in ARM_INPUTS}
    outputs = {arm_port(a, s) for a in arms for s in ARM_OUTPUTS}
    outputs |= {camera_port(c, s) for c in cameras for s in CAMERA_OUTPUTS}
    outputs |= {camera_port(c, s) for c in depth_cameras for s in DEPTH_OUTPUTS}
    if privileged:
        outputs |= set(PRIVILEGED_OUTPUTS)
    return inputs, outputs


class PortContractError(RuntimeError):
    pass


def check_station_ports(station, arms: list[str], cameras: list[str], *, hardware: bool,
                        depth_cameras: list[str] = ()) -> None:
    """Raise PortContractError unless `station` exposes exactly the contract's ports."""
    inputs = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    want_in, want_out = expected_ports(arms, cameras, privileged=not hardware,
                                       depth_cameras=depth_cameras)
    problems = []
    if missing := sorted(want_in - inputs):
        problems.append(f"missing inputs {missing}")
    if missing := sorted(want_out - outputs):
        problems.append(f"missing outputs {missing}")
    if extra := sorted(inputs - want_in):
        problems.append(f"unexpected inputs {extra}")
    if extra := sorted(outputs - want_out):
        leaked = sorted(set(extra) & set(PRIVILEGED_OUTPUTS))
        if hardware and leaked:
            problems.append(f"privileged outputs {leaked} on a hardware station")
        else:
            problems.append(f"unexpected outputs {extra}")
    if problems:
        raise PortContractError("station port contract: " + "; ".join(problems))
