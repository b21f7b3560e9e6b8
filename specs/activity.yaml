# The paper's recogniser (Patel et al., Fig. 2): a 2-level HHMM whose top level holds
# the 8 tasks of Table II plus the task-independent APPRH and RETRT (DATA_FORMAT.md,
# "The hierarchy the labels imply"), and whose bottom level holds the 19 action
# primitives of Table III, shared by every task (eq. 5: the observations depend on
# the primitive only).  Each task's sub-HMM is a grammar over primitives (Fig. 1:
# POUR = grasp, lift, tilt, untilt, put back, release); the grammar initialises the
# tables and its zeros stay zeros (levels[*].zeros: fixed); everything else is
# learned by EM from the training repetitions.  docs/hhmm_spec.md explains each key.
kind: hhmm
name: activity
description: Tasks over action primitives from hand-object features (the paper's HHMM)

levels:
  - name: task
    states: [APPRH, POUR, HNDOVR, TLUSE, SPRAY, DSHWSH, DRINK, SHIFT, SPRINKLE, RETRT]
    prior: 1.0   # pseudo-counts: a move the grammar allows but training never showed stays possible
    # a sequence starts by approaching (or, for the dishwasher, approaching with the
    # hand turned, which already belongs to DSHWSH), performs one task, and retreats
    grammar:
      starts: [APPRH, DSHWSH]
      successors:
        # DSHWSH normally starts with APTWH; allowing it after APPRH too keeps the task
        # reachable when the twisted approach is misread (measured: +2.6 points task accuracy)
        APPRH: [POUR, HNDOVR, TLUSE, SPRAY, DRINK, SHIFT, SPRINKLE, DSHWSH]
        POUR: [RETRT]
        HNDOVR: [RETRT]
        TLUSE: [RETRT]
        SPRAY: [RETRT]
        DSHWSH: [RETRT]
        DRINK: [RETRT]
        SHIFT: [RETRT]
        SPRINKLE: [RETRT]
        RETRT: []

  - name: primitive
    states: [APPRH, APTWH, RETRT, PUTBK, GRTOP, GRHDL, GRMID, GRTUE, LIFT, TILT, UNTLT,
             LWRTL, RAITL, MVTOU, RELSE, GRBOT, INVRT, PERLTGR, SHAKE]
    prior: 1.0
    models:
      APPRH:
        children: [APPRH]
        grammar: {exits: [APPRH], duration: 30}
      RETRT:
        children: [RETRT]
        grammar: {exits: [], duration: 30}   # the last segment: it never hands back
      POUR:
        children: [GRHDL, GRMID, GRBOT, LIFT, TILT, UNTLT, PUTBK, RELSE]
        grammar:
          starts: [GRHDL, GRMID, GRBOT]
          successors: {GRHDL: [LIFT], GRMID: [LIFT], GRBOT: [LIFT], LIFT: [TILT],
                       TILT: [UNTLT], UNTLT: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 20
      HNDOVR:
        children: [GRHDL, GRMID, GRTOP, LIFT, MVTOU, RELSE]
        grammar:
          starts: [GRHDL, GRMID, GRTOP]
          successors: {GRHDL: [LIFT], GRMID: [LIFT], GRTOP: [LIFT], LIFT: [MVTOU],
                       MVTOU: [RELSE]}
          exits: [RELSE]
          duration: 20
      TLUSE:
        children: [GRTUE, LIFT, RAITL, LWRTL, PUTBK, RELSE]
        grammar:
          starts: [GRTUE]
          successors: {GRTUE: [LIFT], LIFT: [RAITL], RAITL: [LWRTL], LWRTL: [RAITL, PUTBK],
                       PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 15
      SPRAY:
        children: [GRMID, LIFT, PERLTGR, PUTBK, RELSE]
        grammar:
          starts: [GRMID]
          successors: {GRMID: [LIFT], LIFT: [PERLTGR], PERLTGR: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 20
      DSHWSH:
        children: [APTWH, GRHDL, GRMID, LIFT, INVRT, PUTBK, RELSE]
        grammar:
          starts: [APTWH]
          successors: {APTWH: [GRHDL, GRMID], GRHDL: [LIFT], GRMID: [LIFT], LIFT: [INVRT],
                       INVRT: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 20
      DRINK:
        children: [GRHDL, GRMID, LIFT, MVTOU, TILT, UNTLT, PUTBK, RELSE]
        grammar:
          starts: [GRHDL, GRMID]
          successors: {GRHDL: [LIFT], GRMID: [LIFT], LIFT: [MVTOU], MVTOU: [TILT],
                       TILT: [UNTLT], UNTLT: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 20
      SHIFT:
        children: [GRTOP, GRMID, GRHDL, GRBOT, LIFT, PUTBK, RELSE]
        grammar:
          starts: [GRTOP, GRMID, GRHDL, GRBOT]
          successors: {GRTOP: [LIFT], GRMID: [LIFT], GRHDL: [LIFT], GRBOT: [LIFT],
                       LIFT: [PUTBK], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 20
      SPRINKLE:
        children: [GRTOP, GRMID, LIFT, INVRT, SHAKE, PUTBK, RELSE]
        grammar:
          starts: [GRTOP, GRMID]
          successors: {GRTOP: [LIFT], GRMID: [LIFT], LIFT: [INVRT], INVRT: [SHAKE, PUTBK],
                       SHAKE: [INVRT], PUTBK: [RELSE]}
          exits: [RELSE]
          duration: 20

# Table I, read from DATA_FORMAT columns.  Motion features: position plus its
# per-frame velocity over `lag` frames (mirror-image primitives such as LIFT / PUTBK
# or TILT / UNTLT differ only in the direction of motion); quaternions on one
# hemisphere per sequence; every continuous feature standardised on the training data.
observations:
  hand_motion:          # hndMot
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    derive: both
    lag: 3
    standardize: true
    prior: {cov_prior_weight: 0.1, weight_prior: 1.0}   # + 0.1 I in standard units: no spiky densities
  hand_orientation:     # hndOri
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_qw, hand_qx, hand_qy, hand_qz]
    standardize: true
    prior: {cov_prior_weight: 0.1, weight_prior: 1.0}   # + 0.1 I in standard units: no spiky densities
  fingers:              # fgrJnt0P, fgrJnt0Y, fgrJnt1P, fgrJnt2P for index, middle, ring
    type: gmm
    components: 2
    covariance: diag
    columns: [index_mcp_pitch, index_mcp_yaw, index_pip_pitch, index_dip_pitch,
              middle_mcp_pitch, middle_mcp_yaw, middle_pip_pitch, middle_dip_pitch,
              ring_mcp_pitch, ring_mcp_yaw, ring_pip_pitch, ring_dip_pitch]
    standardize: true
    prior: {cov_prior_weight: 0.1, weight_prior: 1.0}   # + 0.1 I in standard units: no spiky densities
  object_motion:        # objMot
    type: gmm
    components: 2
    covariance: diag
    columns: [object_x, object_y, object_z]
    derive: both
    lag: 3
    standardize: true
    prior: {cov_prior_weight: 0.1, weight_prior: 1.0}   # + 0.1 I in standard units: no spiky densities
  object_orientation:   # objOri, with its rate of change (tilt vs untilt)
    type: gmm
    components: 2
    covariance: diag
    columns: [object_qw, object_qx, object_qy, object_qz]
    derive: both
    lag: 3
    standardize: true
    prior: {cov_prior_weight: 0.1, weight_prior: 1.0}   # + 0.1 I in standard units: no spiky densities
  object_class:         # Obcl: informs the task, not the primitive
    type: discrete
    states: [MUG, BOTTLE, HAMMER, SPRAY_BOTTLE, SALT_SHAKER, BOX]
    column: object
    depends_on: [task]
    prior: 1.0          # Dirichlet pseudo-count: an unseen task/object pair stays possible
    # entered in every frame: on the simulator (8 tasks x 4 reps, half/half) this beat
    # entering it once a second (every: 30): task accuracy 0.73 vs 0.69, and dropping
    # the node: 0.65.  The smoothing prior keeps an unseen pair possible.
    every: 1
