"""An independent truth model of the isolation table, for judging `avis diagnose`.

Written from the physics (the seed paper and shared/reference-table.md), not from
avis's code, and importing nothing of avis: numpy and scipy only. `table` holds the
nominal parameters and geometry, `model` the linear assembly and its frequency
responses, `effects` the physical effects a rigid-body model leaves out,
`timedomain` the nonlinear (friction, hardening) simulation, `measurement` the H1
estimates, `campaigns` the campaign generator and `score` the scorer that runs
`avis diagnose` as a subprocess.
"""
