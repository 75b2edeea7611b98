"""The studies behind nop's commands: each is a function ``run(options) -> result`` with a
dataclass of options in (the command's flags) and a `StudyResult` out (the JSON it writes,
``to_json()``, its table and files); `nop.cli` only maps flags to options and prints.

===================  ==================================  ===================================================
module               command                             measures
===================  ==================================  ===================================================
`demo`               ``nop demo``                        the paper's experiment, figure and table
`bench`              ``nop bench``                       latency of dynamics, predictors, the loop
`gym_bench`          ``nop bench --gym``                 nop.adapters.gym's vectorised env against MuJoCo
`pareto`             ``nop pareto``                      accuracy against latency, the Pareto front
`envelope`           ``nop envelope``                    predictors over reference amplitude × frequency
`mismatch`           ``nop mismatch``                    predictors on a plant that is not their model
`delays`             ``nop delays``                      the delay estimated online, the known loop's margin
`varying_delay`      ``training/eval_varying_delay.py``  a delay-input P̂ against the numerical predictor
`adaptation`         ``scripts/adaptation_study.py``     online adaptation on the plants of ``nop mismatch``
`noise_sensitivity`  ``scripts/noise_sensitivity.py``    the exact predictor's error from measurement noise
`mujoco_delays`      ``scripts/mujoco_delays.py``        an unknown delay on the MuJoCo plant (the UR5)
`mujoco_report`      ``scripts/mujoco_report.py``        MuJoCo against nop: q̈, RK4, loops, throughput
`plots`                                                  the four-panel figure of `SimResult`s
===================  ==================================  ===================================================
"""
