# The stability boundary that the paper does not have: control period x mass ratio for the
# recursive controller as printed (rft-paper), the improved recursive, decentralized and
# centralized ones, each body's mass scattered 10 % on top (5 draws per cell): 3000 runs.
# The first 4 s of the scenario (the flexion start, where the printed controllers diverge).
# make sweep-boundary (docs/studies.md)
name: period-vs-mass
controllers: [rft, rft-paper, dft, cft]
seed: 0
runs: 25
scenario:
  stages: [1]
  duration: 4
  body_scatter: 0.1
axes:
  dt: [1.0e-4, 2.0e-4, 5.0e-4, 1.0e-3, 2.0e-3, 4.0e-3]
  mass_ratio: [0.5, 0.75, 1.0, 1.25, 1.5]
