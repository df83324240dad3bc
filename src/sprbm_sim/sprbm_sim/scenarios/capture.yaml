# The capture's target and contact (sprbm_sim.contact, docs/model.md "Contact").
# A solid cylinder of 10 kg, 0.08 m radius and 0.4 m long, lying across the net port of the
# robot at Table II's maximum extension 2 (the Bricard's inner joints at z = 1.205 m, the bus at
# the origin), 15 mm above the links' surfaces, moving onto them.
target:
  mass: 10.0                          # kg
  inertia: [0.1493, 0.1493, 0.032]    # kg m^2 about its centre: m (3 r^2 + L^2) / 12, m r^2 / 2
  radius: 0.08                        # m
  length: 0.4                         # m, along its own z axis
  position: [0.0, 0.0, 1.32]          # m, its centre (inertial frame)
  quaternion: [0.7071067811865476, 0.0, 0.7071067811865476, 0.0]   # its axis along the inertial x
  velocity: [0.0, 0.0, -0.1]          # m/s, towards the robot
  angular_velocity: [0.0, 0.0, 0.2]   # rad/s about its own axis (target frame)
contact:
  stiffness: 1.0e+5                   # k, N/m^1.5
  exponent: 1.5                       # n: Hertz's
  damping: 0.2                        # c, s/m (Hunt-Crossley)
  friction: 0.3                       # mu
  slip_speed: 1.0e-3                  # m/s
  substeps: 10                        # RK4 steps a period is split into near contact
  margin: 0.01                        # m
