"""The vx300s ground-truth numbers, typed in from the published parameter table.

Kept independent of the MJCF on purpose: tests compare what MuJoCo compiles from
`assets/vx300s/` against these values. Damping/frictionloss/armature are the values the
model documents as its ground truth (published tuning, plus our chosen dry friction for the
joints the published tuning left at zero).
"""

# body: (parent, pos in parent, mass, com, principal-axes quat wxyz, diaginertia)
BODIES = {
    "base_link": ("world", (0, 0, 0), 0.969034, (-0.0534774, -0.000562575, 0.0205961),
                  (-0.00292324, 0.712517, 0.00480387, 0.701633), (0.0071633, 0.00602451, 0.00169819)),
    "shoulder_link": ("base_link", (0, 0, 0.079), 0.798614, (0.000259233, -3.3552e-06, 0.0116129),
                      (-0.476119, 0.476083, 0.52279, 0.522826), (0.00120156, 0.00113744, 0.0009388)),
    "upper_arm_link": ("shoulder_link", (0, 0, 0.04805), 0.792592, (0.0206949, 4e-10, 0.226459),
                       (0, 0.0728458, 0, 0.997343), (0.00911338, 0.008925, 0.000759317)),
    "upper_forearm_link": ("upper_arm_link", (0.05955, 0, 0.3), 0.322228, (0.105723, 0, 0),
                           (-0.000621631, 0.704724, 0.0105292, 0.709403), (0.00144107, 0.00134228, 0.000152047)),
    "lower_forearm_link": ("upper_forearm_link", (0.2, 0, 0), 0.414823, (0.0513477, 0.00680462, 0),
                           (-0.702604, -0.0796724, -0.702604, 0.0796724), (0.0005911, 0.000546493, 0.000155707)),
    "wrist_link": ("lower_forearm_link", (0.1, 0, 0), 0.115395, (0.046743, -7.6652e-06, 0.010565),
                   (-0.00100191, 0.544586, 0.0026583, 0.8387), (5.45707e-05, 4.63101e-05, 4.32692e-05)),
    "gripper_link": ("wrist_link", (0.069744, 0, 0), 0.251652, (0.0395662, -2.56311e-07, 0.00400649),
                     (0.62033, 0.619916, -0.339682, 0.339869), (0.000689546, 0.000650316, 0.000468142)),
    "gripper_prop_link": ("gripper_link", (0.0485, 0, 0), 0.008009, (0.002378, 2.85e-08, 0),
                          (0, 0, 0.897698, 0.440611), (4.2979e-06, 2.8868e-06, 1.5314e-06)),
    "left_finger_link": ("gripper_link", (0.0687, 0, 0), 0.034796, (0.017344, -0.0060692, 0),
                         (0.449364, 0.449364, -0.54596, -0.54596), (2.48003e-05, 1.417e-05, 1.20797e-05)),
    "right_finger_link": ("gripper_link", (0.0687, 0, 0), 0.034796, (0.017344, 0.0060692, 0),
                          (0.44937, -0.44937, 0.545955, -0.545955), (2.48002e-05, 1.417e-05, 1.20798e-05)),
}

# joint: (body, type, axis, range, damping, frictionloss, armature)
JOINTS = {
    "waist": ("shoulder_link", "hinge", (0, 0, 1), (-3.14158, 3.14158), 2.86, 0.5, 0.0),
    "shoulder": ("upper_arm_link", "hinge", (0, 1, 0), (-1.85005, 1.25664), 6.25, 0.06, 0.004),
    "elbow": ("upper_forearm_link", "hinge", (0, 1, 0), (-1.76278, 1.6057), 8.15, 1.74, 0.072),
    "forearm_roll": ("lower_forearm_link", "hinge", (1, 0, 0), (-3.14158, 3.14158), 3.07, 0.3, 0.060),
    "wrist_angle": ("wrist_link", "hinge", (0, 1, 0), (-1.8675, 2.23402), 1.18, 0.2, 0.0),
    "wrist_rotate": ("gripper_link", "hinge", (1, 0, 0), (-3.14158, 3.14158), 0.78, 0.1, 0.0),
    "left_finger": ("left_finger_link", "slide", (0, 1, 0), (0.021, 0.057), 10.0, 0.0, 0.251),
    "right_finger": ("right_finger_link", "slide", (0, 1, 0), (-0.057, -0.021), 10.0, 0.0, 0.251),
}

ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")

# actuator (named like its joint; gripper drives left_finger): (torque limit, kp)
ACTUATORS = {
    "waist": (35, 25), "shoulder": (57, 76), "elbow": (25, 106), "forearm_roll": (10, 35),
    "wrist_angle": (35, 8), "wrist_rotate": (35, 7), "gripper": (35, 300),
}

PINCH_OFFSET = 0.1  # m along gripper_link's x axis
