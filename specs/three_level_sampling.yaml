# The 3-level hierarchy of specs/three_level_example.yaml (the same `levels`, checked
# by tests/test_simulate_spec.py) with an observation that can be sampled, so that
#   hhmm simulate --spec specs/three_level_sampling.yaml --out data
#   hhmm train --spec specs/three_level_sampling.yaml --data data --out model.npz
# exercises a 3-level model end to end.  The example's own observation (raw hand
# position beside its velocity, standardised) cannot be sampled: a Gaussian over
# (x_t, v_t) per frame gives values no trajectory has.  Here: raw hand features in
# arbitrary units, a diagonal Gaussian per primitive with unit variances and means at
# least 4 standard deviations apart.
kind: hhmm
name: three_level_sampling
description: activity > task > primitive, with shared children at both lower levels
levels:
  - name: activity
    states: [breakfast, tidy_up]
    finish: true
    start: [0.5, 0.5]                 # pi^1 after a finished activity (restart)
    initial: [0.7, 0.3]               # pi^1 at the first frame
    transitions: [[0.2, 0.8], [0.8, 0.2]]
    end: [0.3, 0.3]                   # P(activity finishes | its task finished)
    prior: 0.5
  - name: task
    states: [DRINK, POUR, SHIFT]
    prior: 0.5
    models:
      breakfast:
        children: [POUR, DRINK]
        grammar: {starts: [POUR], successors: {POUR: [DRINK], DRINK: [POUR]}, exits: [DRINK]}
      tidy_up:
        children: [DRINK, SHIFT]
        grammar: {starts: [SHIFT, DRINK], successors: {SHIFT: [DRINK], DRINK: [SHIFT]}}
  - name: primitive
    states: [GRMID, LIFT, TILT, UNTLT, PUTBK, MVTOU, RELSE]
    prior: 1.0
    models:
      DRINK:
        children: [GRMID, LIFT, MVTOU, TILT, UNTLT, PUTBK, RELSE]
        grammar:
          starts: [GRMID]
          successors: {GRMID: [LIFT], LIFT: [MVTOU], MVTOU: [TILT], TILT: [UNTLT],
                       UNTLT: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 8
      POUR:
        children: [GRMID, LIFT, TILT, UNTLT, PUTBK, RELSE]
        grammar:
          starts: [GRMID]
          successors: {GRMID: [LIFT], LIFT: [TILT], TILT: [UNTLT], UNTLT: [PUTBK],
                       PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 8
      SHIFT:
        children: [GRMID, LIFT, PUTBK, RELSE]
        grammar:
          starts: [GRMID]
          successors: {GRMID: [LIFT], LIFT: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 8
observations:
  hand:
    type: gaussian
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    depends_on: [primitive]
    # raw columns, not standardised: the columns a sample writes are the node's values
    cpd:
      # rows: GRMID, LIFT, TILT, UNTLT, PUTBK, MVTOU, RELSE (the level's state order)
      mean: [[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 4], [4, 4, 0], [4, 0, 4], [0, 4, 4]]
      cov: [[1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1], [1, 1, 1]]
