# The capture envelope that the paper asks about ("whether the SPRBM can capture rotating
# targets"): Fig. 6's third stage alone (the Bricard closing from maximum extension 2 onto the
# stage-3 target in 2 s and 0.02 rad past the contact (a grip with preload), then 10 s to detumble
# it), over the target's spin rate, the axis it spins
# about (0: its own axis, 90: end over end) and its offset from the clamp's centre, for the
# compliant rft, the stiff rft and cft; each body's mass scattered 5 % in the controllers' model
# (2 draws per cell): 180 runs. make sweep-capture (docs/studies.md, "The capture envelope")
name: capture-envelope
controllers: [rft-compliant, rft, cft]
seed: 0
runs: 2
scenario:
  stages: [3]
  t_track: 2
  duration: 12
  clamp_squeeze: 0.02
  body_scatter: 0.05
axes:
  target_spin: [0.1, 0.25, 0.5, 1.0, 2.0]
  target_tumble: [0, 45, 90]
  target_offset: [0.0, 0.01]
