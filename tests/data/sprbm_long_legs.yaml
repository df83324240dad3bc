# A second SPRBM for the tests: the default model (src/sprbm_sim/sprbm_sim/models/sprbm.yaml)
# with other leg links (i1 0.52 m, i2 0.56 m instead of 0.5), the leg joints #i1 at radius 0.105 m
# instead of 0.1, and other masses (bus 14 kg, base 1.3 kg, leg links 0.7 kg, Bricard links
# 0.65 kg) and inertias. The experiment and the node graph run on it with no code change
# (tests/test_second_model.py).
# The default SPRBM model: Table I of the paper (masses, inertias, sizes), the topology of its
# Fig. 3, and the geometry the paper leaves out, reconstructed here and
# checked against Table II (docs/model.md, "The model file").
#
# Conventions
# - Bodies are listed in tree order, which is also the velocity order of Eqs. (1)-(2):
#   bus (6), th1, th11, th21, th31, th12, th22, th32, w12A(3), w22A(3), w32A(3), th12B, th22B, th32B.
# - A joint's `origin` places its joint frame in the parent body's frame (URDF style:
#   translation xyz, then rotation rpy = Rz(yaw) Ry(pitch) Rx(roll), radians). The child body's
#   frame is the joint frame turned by the joint's own motion (revolute: about `axis`;
#   spherical: by its quaternion). `com` and `inertia` are in the body's own frame; `inertia` is
#   about the centre of mass (principal moments, or a 3x3 matrix).
# - Every revolute coordinate is the paper's joint angle itself (Table II), so offsets and signs
#   between the paper's convention and the Denavit-Hartenberg one are folded into the origins:
#   theta_paper = pi - theta_DH at #iB and at C1-C3 (the rotations by pi below).
# - Zero gravity (free-floating in orbit).
name: sprbm
bodies:
  - name: b                       # satellite bus, free-floating; frame at its centre of mass
    parent: null
    joint: {name: bus, type: free}
    mass: 14.0
    com: [0, 0, 0]
    inertia: [1.35, 1.35, 0.9]      # J_Cb, z along the 0.5 m height
    shape: {box: [0.3, 0.3, 0.5]}

  - name: "1"                     # rotational base, joint #1 at the centre of the bus top face
    parent: b
    # Choice: the paper does not say where #1 sits on the bus; the top face centre is used.
    joint: {name: "#1", type: revolute, axis: [0, 0, 1], origin: {xyz: [0, 0, 0.25]}}
    mass: 1.3
    com: [0, 0, 0.04]             # mid-height of the 0.08 m cylinder
    # Choice: Table I gives diag(0.025, 0.045, 0.025) without naming the spin axis. The
    # distinct (largest) moment is taken as the spin axis, our z (as for a flat disk).
    inertia: [0.025, 0.025, 0.045]
    shape: {cylinder: {radius: 0.105, length: 0.08, axis: [0, 0, 1], from: [0, 0, 0]}}

  # 3RRS legs. #i1 sits on the base's top face at radius r1 = 0.1 m, azimuth psi_i = 0, 120,
  # 240 deg (the azimuths of the Bricard's #iB joints). Joint frame: x radial out, y = bus z,
  # z = joint axis (tangent); theta_i1 turns the link from the outward radial direction
  # toward the far side of the bus. Link frames: x along the 0.5 m link.
  - name: "11"
    parent: "1"
    joint: {name: "#11", type: revolute, axis: [0, 0, 1],
            origin: {xyz: [0.105, 0.0, 0.08], rpy: [1.5707963267948966, 0, 0.0]}}
    mass: 0.7
    com: [0.26, 0, 0]
    inertia: [0.00035, 0.0177, 0.0177]   # Table I's diag(0.017, 0.017, 0.0003), long axis = our x
    shape: {cylinder: {radius: 0.02, length: 0.52, axis: [1, 0, 0], from: [0, 0, 0]}}
  - name: "21"
    parent: "1"
    joint: {name: "#21", type: revolute, axis: [0, 0, 1],
            origin: {xyz: [-0.05249999999999998, 0.09093266739736607, 0.08], rpy: [1.5707963267948966, 0, 2.0943951023931957]}}
    mass: 0.7
    com: [0.26, 0, 0]
    inertia: [0.00035, 0.0177, 0.0177]
    shape: {cylinder: {radius: 0.02, length: 0.52, axis: [1, 0, 0], from: [0, 0, 0]}}
  - name: "31"
    parent: "1"
    joint: {name: "#31", type: revolute, axis: [0, 0, 1],
            origin: {xyz: [-0.05250000000000005, -0.09093266739736602, 0.08], rpy: [1.5707963267948966, 0, 4.1887902047863905]}}
    mass: 0.7
    com: [0.26, 0, 0]
    inertia: [0.00035, 0.0177, 0.0177]
    shape: {cylinder: {radius: 0.02, length: 0.52, axis: [1, 0, 0], from: [0, 0, 0]}}

  # #i2 at the end of link i1, axis parallel to #i1; link i2 points along theta_i1 + theta_i2 + pi.
  - name: "12"
    parent: "11"
    joint: {name: "#12", type: revolute, axis: [0, 0, 1], origin: {xyz: [0.52, 0, 0], rpy: [0, 0, 3.141592653589793]}}
    mass: 0.7
    com: [0.28, 0, 0]
    inertia: [0.00035, 0.0177, 0.0177]
    shape: {cylinder: {radius: 0.02, length: 0.56, axis: [1, 0, 0], from: [0, 0, 0]}}
  - name: "22"
    parent: "21"
    joint: {name: "#22", type: revolute, axis: [0, 0, 1], origin: {xyz: [0.52, 0, 0], rpy: [0, 0, 3.141592653589793]}}
    mass: 0.7
    com: [0.28, 0, 0]
    inertia: [0.00035, 0.0177, 0.0177]
    shape: {cylinder: {radius: 0.02, length: 0.56, axis: [1, 0, 0], from: [0, 0, 0]}}
  - name: "32"
    parent: "31"
    joint: {name: "#32", type: revolute, axis: [0, 0, 1], origin: {xyz: [0.52, 0, 0], rpy: [0, 0, 3.141592653589793]}}
    mass: 0.7
    com: [0.28, 0, 0]
    inertia: [0.00035, 0.0177, 0.0177]
    shape: {cylinder: {radius: 0.02, length: 0.56, axis: [1, 0, 0], from: [0, 0, 0]}}

  # Spherical joints S1-S3 at the end of link i2. Link iA's frame is the Bricard's DH frame at
  # its #iB joint (origin = the S centre, z = the #iB axis); the link runs along -x to the
  # C joint before it. The joint coordinate is the quaternion of iA relative to i2 (w first).
  - name: 12A
    parent: "12"
    joint: {name: S1, type: spherical, origin: {xyz: [0.56, 0, 0]}}
    mass: 0.65
    com: [-0.25, 0, 0]
    inertia: [0.0003, 0.017, 0.017]
    shape: {cylinder: {radius: 0.02, length: 0.5, axis: [1, 0, 0], from: [-0.5, 0, 0]}}
  - name: 22A
    parent: "22"
    joint: {name: S2, type: spherical, origin: {xyz: [0.56, 0, 0]}}
    mass: 0.65
    com: [-0.25, 0, 0]
    inertia: [0.0003, 0.017, 0.017]
    shape: {cylinder: {radius: 0.02, length: 0.5, axis: [1, 0, 0], from: [-0.5, 0, 0]}}
  - name: 32A
    parent: "32"
    joint: {name: S3, type: spherical, origin: {xyz: [0.56, 0, 0]}}
    mass: 0.65
    com: [-0.25, 0, 0]
    inertia: [0.0003, 0.017, 0.017]
    shape: {cylinder: {radius: 0.02, length: 0.5, axis: [1, 0, 0], from: [-0.5, 0, 0]}}

  # Bricard revolute joints #iB (passive), at the S centre. DH: T = Rz(th) Tx(a) Rx(alpha),
  # a = 0.5 m, alpha = +30 deg on the iB links and -30 deg on the iA links, d = 0.
  # th_DH = pi - theta_paper: the origin turns by pi and the axis is -z.
  - name: 12B
    parent: 12A
    joint: {name: "#12B", type: revolute, axis: [0, 0, -1], origin: {rpy: [0, 0, 3.141592653589793]}}
    mass: 0.6
    com: [0.25, 0, 0]
    inertia: [0.0003, 0.017, 0.017]
    shape: {cylinder: {radius: 0.02, length: 0.5, axis: [1, 0, 0], from: [0, 0, 0]}}
  - name: 22B
    parent: 22A
    joint: {name: "#22B", type: revolute, axis: [0, 0, -1], origin: {rpy: [0, 0, 3.141592653589793]}}
    mass: 0.6
    com: [0.25, 0, 0]
    inertia: [0.0003, 0.017, 0.017]
    shape: {cylinder: {radius: 0.02, length: 0.5, axis: [1, 0, 0], from: [0, 0, 0]}}
  - name: 32B
    parent: 32A
    joint: {name: "#32B", type: revolute, axis: [0, 0, -1], origin: {rpy: [0, 0, 3.141592653589793]}}
    mass: 0.6
    com: [0.25, 0, 0]
    inertia: [0.0003, 0.017, 0.017]
    shape: {cylinder: {radius: 0.02, length: 0.5, axis: [1, 0, 0], from: [0, 0, 0]}}

# Cut joints (removed from the tree, closed by 5 constraint equations each; Section II-B).
# Side a: the end of link iB, frame Tx(0.5) Rx(+30deg) (the next DH frame). Side b: the far end
# of link (i+1)A, frame Tx(-0.5) Rx(+30deg) Rz(pi) (rpy [-30deg, 0, pi]); with axis -z the cut
# angle is the paper's C angle (pi - theta_DH).
cut_joints:
  - {name: C1, type: revolute, body_a: 12B, origin_a: {xyz: [0.5, 0, 0], rpy: [0.5235987755982988, 0, 0]},
     body_b: 22A, origin_b: {xyz: [-0.5, 0, 0], rpy: [-0.5235987755982988, 0, 3.141592653589793]}, axis: [0, 0, -1]}
  - {name: C2, type: revolute, body_a: 22B, origin_a: {xyz: [0.5, 0, 0], rpy: [0.5235987755982988, 0, 0]},
     body_b: 32A, origin_b: {xyz: [-0.5, 0, 0], rpy: [-0.5235987755982988, 0, 3.141592653589793]}, axis: [0, 0, -1]}
  - {name: C3, type: revolute, body_a: 32B, origin_a: {xyz: [0.5, 0, 0], rpy: [0.5235987755982988, 0, 0]},
     body_b: 12A, origin_b: {xyz: [-0.5, 0, 0], rpy: [-0.5235987755982988, 0, 3.141592653589793]}, axis: [0, 0, -1]}

# Driven joints, in the order of u_M (Eq. 5): motors and encoders at #1, #11, #21, #31, C1-C3.
motors: ["1", "11", "21", "31", C1, C2, C3]
# Six-axis force/torque sensors (Section II-B).
ft_sensors: [C1, C2, C3]
# Bodies whose inboard joint speeds are the independent speeds q_I of Eq. (3).
independent: [b, "1", "11", "21", "31", 12B]

# Table II: the independent joints of each state (theta_i1 equal on the three legs).
states:
  flexion:         {"1": 0.0, "11": 0.2713, "21": 0.2713, "31": 0.2713, 12B: 4.0226}
  max_extension_1: {"1": 0.0, "11": -0.2894, "21": -0.2894, "31": -0.2894, 12B: 2.0534}
  max_extension_2: {"1": 0.0, "11": 0.5721, "21": 0.5721, "31": 0.5721, 12B: 0.4027}

# Table II's dependent joints, printed beside ours in reports (not used by the physics). The
# quaternions are known not to match this geometry (see README): the third is not even unit.
paper_dependent:
  flexion:         {theta_i2: 5.8795, Q_iA: [0.2275, 0.4912, 0.6695, 0.5086]}
  max_extension_1: {theta_i2: 5.1731, Q_iA: [0.7067, 0.6173, 0.0245, 0.3448]}
  max_extension_2: {theta_i2: 4.1101, Q_iA: [0.4885, 0.5986, 0.0663, 0.3077]}

# The assembled configuration on the assembly branch of Table II: the threefold-symmetric
# "crown" of the Bricard at maximum extension 1, derived at load time from this file's own
# geometry (sprbm_sim/reference.py). Other states are reached from it by continuation in the
# independent joints, so they stay on this branch.
reference_state: {crown: max_extension_1}
