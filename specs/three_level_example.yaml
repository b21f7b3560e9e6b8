# A 3-level hierarchy: activity -> task -> primitive (a new hierarchy declared in YAML,
# no code).  A morning routine calls tasks; tasks call primitives; primitives emit
# hand features.  Shared children: LIFT serves both tasks, and the task DRINK serves
# both activities.  The top level has a finish flag (F1): an activity may end, after
# which the top restarts from its `initial`/`start` distribution (`start` after F1).
kind: hhmm
name: three_level_example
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
    derive: both
    lag: 2
    standardize: true
    depends_on: [primitive]
