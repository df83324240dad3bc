# Fig. 6's third stage (sprbm_sim.contact, docs/model.md "Contact"): the default capture file's
# target waiting, at rest, at the clamp's pose, which the clamp derives from its size (the
# Bricard closed onto it at three points from maximum extension 2). `placement: clamp` reads
# position and quaternion relative to that pose: an offset in the net port's frame (z along its
# axis) and a turn from its frame.
target:
  placement: clamp
  mass: 10.0                          # kg
  inertia: [0.1493, 0.1493, 0.032]    # kg m^2 about its centre: m (3 r^2 + L^2) / 12, m r^2 / 2
  radius: 0.08                        # m
  length: 0.4                         # m, along its own z axis
  position: [0.0, 0.0, 0.0]           # m, from the clamp's centre, port frame
  quaternion: [1.0, 0.0, 0.0, 0.0]    # its axis along the port's
  velocity: [0.0, 0.0, 0.0]           # m/s, inertial frame
  angular_velocity: [0.0, 0.0, 0.0]   # rad/s, target frame
contact:
  stiffness: 1.0e+5                   # k, N/m^1.5
  exponent: 1.5
  damping: 0.2                        # c, s/m
  friction: 0.3
  slip_speed: 1.0e-3                  # m/s
  substeps: 10
  margin: 0.01                        # m
