# The paper's recogniser (Patel et al., Fig. 2): a 2-level HHMM whose top level holds
# the 8 tasks of Table II plus the task-independent APPRH and RETRT (DATA_FORMAT.md,
# "The hierarchy the labels imply"), and whose bottom level holds the 19 action
# primitives of Table III, shared by every task (eq. 5: the observations depend on
# the primitive only).  Each task's sub-HMM is a grammar over primitives (Fig. 1:
# POUR = grasp, lift, tilt, untilt, put back, release); the grammar initialises the
# tables and its zeros stay zeros (levels[*].zeros: fixed); everything else is
# learned by EM from the training repetitions.  docs/spec_reference.md explains each key.
kind: hhmm
name: activity
description: Tasks over action primitives from hand-object features (the paper's HHMM)

levels:
  - name: task
    states: [APPRH, POUR, HNDOVR, TLUSE, SPRAY, DSHWSH, DRINK, SHIFT, SPRINKLE, RETRT]
    prior: 1.0   # pseudo-counts: a move the grammar allows but training never showed stays possible
    # APPRH and RETRT belong to no task (the task cannot be known before the grasp or
    # after the release): left out of task accuracy and of a sequence's task
    independent: [APPRH, RETRT]
    # a sequence starts by approaching (or, for the dishwasher, approaching with the
    # hand turned, which already belongs to DSHWSH), performs one task, and retreats
    grammar:
      starts: [APPRH, DSHWSH]
      successors:
        # DSHWSH starts with APTWH.  Allowing it after APPRH too had kept the task
        # reachable when the twisted approach was misread (+2.6 points with the raw
        # Table I features); with the features below the twist is read and the
        # workaround cost the APTWH frames (simulator, dev seeds 1-6: task 0.985 with
        # it, 0.988 without)
        APPRH: [POUR, HNDOVR, TLUSE, SPRAY, DRINK, SHIFT, SPRINKLE]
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

# The observation layer (Table I read from DATA_FORMAT columns, docs/hhmm_spec.md).
# Every choice below was measured on simulator data that is not the reported test
# split (tracking.world seeds 1-6, train on repetitions 1-2, test on 3-4 of each;
# the paper's protocol is reported on seed 0): see the ablation in docs/hhmm_spec.md.
#
# * Motion, not poses: the paper's features are "hand motion in Cartesian space", and
#   mirror-image primitives (LIFT / PUTBK, TILT / UNTLT, RAITL / LWRTL) differ only in
#   the direction of motion, so positions enter as velocities over `lag` frames
#   (causal backward differences, NaN propagated) and as quantities that do not change
#   with where the object happens to stand: heights, distances travelled from the
#   start (`origin: start`, `transform: planar` = horizontal, vertical), speeds.
# * Orientations through the up axis (`transform: up`: the vertical component of each
#   body axis), which is the same for q and -q and for any heading of the scene; the
#   object, symmetric about its own axis, only through its tilt.
# * Task-specific primitive models: motion nodes depend on [task, primitive] (a POUR's
#   lift rises higher than a SHIFT's; the paper's eq. 5 shares them between tasks:
#   task accuracy 0.82 shared vs 0.99 task-specific).  A (task, primitive) pair that
#   training never showed backs off to the shared primitive model (models.recognizer,
#   `backoff`; task 0.975 -> 0.988, every test sequence right).
# * Grasp posture (hand orientation, where the hand sits on the object, how closed it
#   is) is constant from grasp to release and depends on the grasp and the object,
#   not on the primitive; with two training repetitions per task it otherwise decides
#   the task from a grasp never seen with it.  It enters shared over tasks, with
#   emission weight 0.05 (about one frame in twenty), as a constant attribute should.
# * Emission weight 0.5 on the motion nodes: eleven nodes conditionally independent
#   given the state, and frames that are far from independent, overcount evidence.
# * Covariance prior 0.01 in standard units (the engine now rescues the likelihood
#   underflow that 0.1 had worked around: 0.1 measured 1.4 points worse on primitives).
observations:
  hand_height:         # hndMot: height of the palm and its rate
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_z]
    derive: both
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_travel:         # hndMot: rate of the (horizontal, vertical) displacement from the rest
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    origin: start
    transform: planar
    derive: velocity
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_speed:          # hndMot
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    derive: [speed]
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_turn:           # hndOri: rate of the body axes' vertical components
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_qw, hand_qx, hand_qy, hand_qz]
    transform: up
    derive: velocity
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  finger_motion:       # fgrJnt*: joint rates of index, middle, ring (closing, opening)
    type: gmm
    components: 2
    covariance: diag
    columns: [index_mcp_pitch, index_mcp_yaw, index_pip_pitch, index_dip_pitch,
              middle_mcp_pitch, middle_mcp_yaw, middle_pip_pitch, middle_dip_pitch,
              ring_mcp_pitch, ring_mcp_yaw, ring_pip_pitch, ring_dip_pitch]
    derive: velocity
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  closure_rate:        # fgrJnt*: rate of the overall flexion (norm of the 12 joints)
    type: gmm
    components: 2
    covariance: diag
    columns: [index_mcp_pitch, index_mcp_yaw, index_pip_pitch, index_dip_pitch,
              middle_mcp_pitch, middle_mcp_yaw, middle_pip_pitch, middle_dip_pitch,
              ring_mcp_pitch, ring_mcp_yaw, ring_pip_pitch, ring_dip_pitch]
    transform: norm
    derive: velocity
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_approach:       # hand relative to the object: rate of (horizontal, vertical) offset
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    relative_to: [object_x, object_y, object_z]
    transform: planar
    derive: velocity
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_height:       # objMot: height of the object and its rate
    type: gmm
    components: 2
    covariance: diag
    columns: [object_z]
    derive: both
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_travel:       # objMot: (horizontal, vertical) displacement from its place, and rate
    type: gmm
    components: 2
    covariance: diag
    columns: [object_x, object_y, object_z]
    origin: start
    transform: planar
    derive: both
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_speed:        # objMot
    type: gmm
    components: 2
    covariance: diag
    columns: [object_x, object_y, object_z]
    derive: [speed]
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_tilt:         # objOri: cosine of the tilt from upright, and its rate
    type: gmm
    components: 2
    covariance: diag
    columns: [object_qw, object_qx, object_qy, object_qz]
    transform: tilt
    derive: both
    lag: 5
    standardize: true
    depends_on: [task, primitive]
    weight: 0.5
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_posture:        # hndOri: up axis in the palm frame (twisted, palm down, side)
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_qw, hand_qx, hand_qy, hand_qz]
    transform: up
    standardize: true
    depends_on: [primitive]
    weight: 0.05
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  grip_offset:         # where the hand sits on the object (horizontal, vertical)
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    relative_to: [object_x, object_y, object_z]
    transform: planar
    standardize: true
    depends_on: [primitive]
    weight: 0.05
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  closure:             # how closed the hand is (norm of the 12 joint angles)
    type: gmm
    components: 2
    covariance: diag
    columns: [index_mcp_pitch, index_mcp_yaw, index_pip_pitch, index_dip_pitch,
              middle_mcp_pitch, middle_mcp_yaw, middle_pip_pitch, middle_dip_pitch,
              ring_mcp_pitch, ring_mcp_yaw, ring_pip_pitch, ring_dip_pitch]
    transform: norm
    standardize: true
    depends_on: [primitive]
    weight: 0.05
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}

# Obcl: the object class is constant over a sequence, so it is entered once, on the
# task the sequence performs (models.hhmm.sequence_obs: an exact h-transform of the top
# level), with P(object | task) learned from one count per training sequence; an
# unseen task/object pair (a HANDOVER of the BOX) costs a bounded factor.  Entered in
# every frame it multiplied its evidence by the sequence length (DESIGN.md).
sequence_observations:
  object_class:
    column: object
    states: [MUG, BOTTLE, HAMMER, SPRAY_BOTTLE, SALT_SHAKER, BOX]
    informs: task
    independent_of: [APPRH, RETRT]
    prior: 0.5          # Dirichlet pseudo-count per (task, object) entry
