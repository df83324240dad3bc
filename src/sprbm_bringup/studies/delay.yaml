# The cost of communication delay to tracking (docs/delay.md): the free-running graph's model
# (schedule free: every node on its own tick, the newest message of each input), every message
# class delayed by `delay` steps, each message 0..delay_jitter steps more; the four controllers
# that run in the graph, at 1 kHz, the first 4 s of the scenario (the flexion start, as the
# stability boundary's study). 2 draws of the jitter per cell: 144 runs, ~5 min on 2 cores.
# make sweep-delay
name: delay-vs-jitter
controllers: [rft, rpd, dft, cft]
seed: 0
runs: 2
scenario:
  stages: [1]
  duration: 4
  schedule: free
axes:
  delay: [0, 1, 2, 4, 8, 16]
  delay_jitter: [0, 2, 4]
