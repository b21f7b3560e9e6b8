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
# The choices below were first made on the original simulator (tracking.world seeds 1-6,
# train on repetitions 1-2, test on 3-4; the paper's protocol is reported on seed 0:
# docs/hhmm_spec.md), then re-examined on the development worlds of the cross-world
# protocol (models.activity.worlds_protocol, worlds 1-8 of tracking.worlds: their own
# grammars, hands, conventions, speeds, sensors and frame rates; train on repetitions
# 1-4, test on 5-8).  Figures below marked "dev" are development worlds 1, 2, 4 and 6
# (the hardest), HHMM task / primitive accuracy; report worlds were never used.
#
# * Motion, not poses: the paper's features are "hand motion in Cartesian space", and
#   mirror-image primitives (LIFT / PUTBK, TILT / UNTLT, RAITL / LWRTL) differ only in
#   the direction of motion, so positions enter as velocities and as quantities that
#   do not change with where the object happens to stand: heights, distances
#   travelled from the start (`origin: start`, `transform: planar` = horizontal,
#   vertical), speeds.
# * Velocities over 0.2 s (`lag_seconds`: frames from each dataset's fps, per second),
#   centred on the frame (`difference: central`): a backward difference describes the
#   motion of lag / 2 frames ago and sees every boundary between two primitives late
#   (dev: primitive 0.846 -> 0.866 with weights 0.5; lag 5 frames -> 0.2 s: 0.896 ->
#   0.899 with the weights below, and the same at every frame rate).  Online, the
#   features of a frame are known 0.1 s after it (OnlineHHMM.delay), counted in the
#   live figures.
# * Orientations through the up axis (`transform: up`: the vertical component of each
#   body axis), which is the same for q and -q and for any heading of the scene; the
#   object, symmetric about its own axis, only through its tilt.
# * Task-specific primitive models for the OBJECT's motion: the object nodes depend on
#   [task, primitive] (a POUR's lift rises higher than a SHIFT's; the paper's eq. 5
#   shares them between tasks: task accuracy 0.82 shared vs 0.99 task-specific on the
#   original world; dev, with motion weight 0.05: task 0.859 shared vs 0.946
#   task-specific, primitive 0.881 vs 0.884).  A (task, primitive) pair that training
#   never showed backs off to the shared primitive model (models.recognizer, `backoff`).
# * The HAND's motion (height, travel, speed, turn, fingers, closing, approach) depends
#   on the primitive only, shared by the tasks: how the hand turns and closes while it
#   carries an object follows the grasp (a top grasp turns the hand otherwise than a
#   middle one), which a task's few training repetitions show with one or two grasps,
#   while what the task does is what the object does.  Task-specific hand models read a
#   SHIFT carried with an unseen grasp as a DSHWSH from the hand's turn alone.  Dev
#   worlds 1-8, task mean / worst, primitive mean / worst: task-specific 0.967 / 0.904,
#   0.912 / 0.878; shared turn only 0.964 / 0.902, 0.908 / 0.877; shared turn and
#   fingers 0.970 / 0.924, 0.910 / 0.881; + approach 0.970 / 0.923, 0.912 / 0.881; every
#   hand node shared 0.982 / 0.926, 0.913 / 0.887 (kept).  Weights with it: hand 0.02
#   0.981 / 0.893, 0.920 / 0.890; 0.015 0.980 / 0.892, 0.917 / 0.891; 0.005 0.975 /
#   0.920, 0.904 / 0.876; hand 0.02 and object 0.015 0.977 / 0.893, 0.918 / 0.888;
#   posture 0.003 0.980 / 0.928, 0.912 / 0.885.  The paper's protocol on the original
#   world (10 seeds): task 0.966 -> 0.976, primitive 0.914 -> 0.915.  Worlds 9-16,
#   drawn after the choice and development worlds since: task-specific 0.924 / 0.737,
#   0.926 / 0.895; shared 0.948 / 0.833, 0.923 / 0.896.
# * Grasp posture (hand orientation, where the hand sits on the object, how closed it
#   is) is constant from grasp to release and depends on the grasp and the object,
#   not on the primitive; with few training repetitions per task it otherwise decides
#   the task from a grasp never seen with it.  It enters shared over tasks, weighted a
#   tenth of the motion nodes (dev, motion weight 0.02: posture like motion, task 0.953 /
#   primitive 0.883, a tenth 0.945 / 0.895; motion weight 0.01: a tenth 0.948 / 0.896,
#   0.3 of motion 0.946 / 0.897).
# * Emission weight 0.01 on the motion nodes (tempering): eleven nodes conditionally
#   independent given the state, on frames that are far from independent (smooth
#   motion, differences over 0.2 s), overcount their evidence, so the grammar, the
#   durations and the object class counted for nothing (dev, centred differences:
#   weight 0.5: 0.921 / 0.866; 0.2: 0.921 / 0.869; 0.1: 0.928 / 0.873; 0.05: 0.946 /
#   0.884; 0.02: 0.945 / 0.895; 0.01: 0.948 / 0.896; 0.005: 0.940 / 0.884).
# * Covariance prior 0.01 in standard units (the engine now rescues the likelihood
#   underflow that 0.1 had worked around: 0.1 measured 1.4 points worse on primitives).
# * Tried, not adopted: a memory of the object's orientation (a node of the object's up
#   axes with `derive: [least]`, the running minimum since the start, given [task,
#   primitive]), so that the frames after a distinctive move (the put-back after a
#   dishwasher's inversion) tell the task apart.  Dev 1-8, task mean / worst, primitive
#   mean / worst: without 0.967 / 0.904, 0.912 / 0.878; weight 0.01: 0.884 / 0.726,
#   0.865 / 0.805; 0.001: 0.974 / 0.884, 0.906 / 0.873; 0.0003: 0.979 / 0.915, 0.911 /
#   0.876.  But one value per sequence, fitted per (task, primitive) from few
#   repetitions, gives tight Gaussians that an unusual test sequence falls far outside:
#   with 2 training repetitions per task (the paper's protocol on the original world)
#   task fell from 0.966 to 0.874 at 0.0003; a covariance prior of 1.0 (standard units)
#   undoes both the loss and the gain, 0.1 keeps the paper's 0.966 and gains dev 0.3
#   points.
# * Tried, not adopted: the object's lean towards the person (`transform: lean`, `facing:
#   {from: [object_x, object_y], to: [hand_x, hand_y]}`, given [task, primitive], like
#   object_tilt).  It separates a world's pours from its drinks where the tilt cannot
#   (world 13: +0.8 against -0.45 during TILT), but that world's POUR / DRINK confusion
#   comes from the object's travel (a pour that sometimes moves the container first),
#   and elsewhere the node adds task evidence where objects' axes differ: dev 1-16 task
#   0.965 / 0.833 -> 0.944 / 0.833, primitive 0.918 / 0.887 -> 0.913 / 0.862.
# * Tried, not adopted: heavy tails on the object's nodes (`dof: nu`, Student t
#   components fitted by EM with nu fixed).  These nodes, given [task, primitive], are
#   fitted on a few training repetitions whose frames are strongly correlated, so a
#   test repetition whose object stands a little higher or travels a little further
#   than its task's training range pays a penalty growing with the squared distance
#   (a t: (nu + d) / 2 log(distance^2)).  Dev 1-16, task labels given in training, task
#   mean / worst, primitive mean / worst: Gaussian 0.976 / 0.883, 0.918 / 0.885; all
#   four object nodes t with nu 3: 0.971 / 0.904, 0.911 / 0.882; 5: 0.977 / 0.904,
#   0.913 / 0.883; 10: 0.981 / 0.918, 0.915 / 0.886; 20: 0.984 / 0.918, 0.917 / 0.888;
#   40: 0.980 / 0.884, 0.917 / 0.886; height and displacement only, nu 10: 0.983 /
#   0.918, 0.917 / 0.886; 20: 0.984 / 0.918, 0.918 / 0.886 (shift_06 in world 3, spray
#   in 6 and 9, sprinkle in 10 corrected, none lost); 40: 0.980 / 0.884, 0.918 / 0.885.
#   But with 2 training repetitions per task (the paper's protocol on the original
#   world, seeds 1 and 2) the far frames' penalty was the evidence that told a
#   HANDOVER from a SHIFT: height and displacement t with nu 20, 40 and even 100 read
#   hndovr_03 as SHIFT (and shift_03 as HNDOVR on seed 1): sequences 1.0 -> 0.875 /
#   0.938, task 0.987 / 0.991 -> 0.919 / 0.955 (nu 20, either top mode).
# * The speed's rate (`derive: speed_rate`) did not help (dev: 0.947 / 0.884 with it,
#   0.946 / 0.884 without, weights 0.05) and is left out.
observations:
  hand_height:         # hndMot: height of the palm and its rate
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_z]
    derive: both
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_travel:         # hndMot: rate of the (horizontal, vertical) displacement from the rest
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    origin: start
    transform: planar
    derive: velocity
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_speed:          # hndMot
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    derive: [speed]
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_turn:           # hndOri: rate of the body axes' vertical components
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_qw, hand_qx, hand_qy, hand_qz]
    transform: up
    derive: velocity
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  finger_motion:       # fgrJnt*: joint rates of index, middle, ring (closing, opening)
    type: gmm
    components: 2
    covariance: diag
    columns: [index_mcp_pitch, index_mcp_yaw, index_pip_pitch, index_dip_pitch,
              middle_mcp_pitch, middle_mcp_yaw, middle_pip_pitch, middle_dip_pitch,
              ring_mcp_pitch, ring_mcp_yaw, ring_pip_pitch, ring_dip_pitch]
    derive: velocity
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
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
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_approach:       # hand relative to the object: rate of (horizontal, vertical) offset
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_x, hand_y, hand_z]
    relative_to: [object_x, object_y, object_z]
    transform: planar
    derive: velocity
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_height:       # objMot: height of the object and its rate
    type: gmm
    components: 2
    covariance: diag
    columns: [object_z]
    derive: both
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [task, primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_travel:       # objMot: (horizontal, vertical) displacement from its place, and rate
    type: gmm
    components: 2
    covariance: diag
    columns: [object_x, object_y, object_z]
    origin: start
    transform: planar
    derive: both
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [task, primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_speed:        # objMot
    type: gmm
    components: 2
    covariance: diag
    columns: [object_x, object_y, object_z]
    derive: [speed]
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [task, primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  object_tilt:         # objOri: cosine of the tilt from upright, and its rate
    type: gmm
    components: 2
    covariance: diag
    columns: [object_qw, object_qx, object_qy, object_qz]
    transform: tilt
    derive: both
    lag_seconds: 0.2
    difference: central
    standardize: true
    depends_on: [task, primitive]
    weight: 0.01
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}
  hand_posture:        # hndOri: up axis in the palm frame (twisted, palm down, side)
    type: gmm
    components: 2
    covariance: diag
    columns: [hand_qw, hand_qx, hand_qy, hand_qz]
    transform: up
    standardize: true
    depends_on: [primitive]
    weight: 0.001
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
    weight: 0.001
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
    weight: 0.001
    prior: {cov_prior_weight: 0.01, weight_prior: 1.0}

# Obcl: the object class is constant over a sequence, so it is entered once, on the
# task the sequence performs (models.hhmm.sequence_obs: an exact h-transform of the top
# level), with P(object | task) learned from one count per training sequence; an
# unseen task/object pair (a HANDOVER of the BOX) costs a bounded factor.  Entered in
# every frame it multiplied its evidence by the sequence length (DESIGN.md).  The
# pseudo-count 0.1 (an unseen pair costs ln(4.1 / 0.1) = 3.7 nats against a pair seen
# in all 4 training sequences): with 0.5 (ln 9 = 2.2 nats) a salt shaker turned over was
# read as a dishwasher's mug (dev worlds 1-16, task labels given in training: task
# 0.974 / 0.883 with 0.5, 0.976 / 0.883 with 0.1, primitive 0.919 / 0.887 and 0.918 /
# 0.885; on dev 1-8 with the task hidden, the two were identical).
sequence_observations:
  object_class:
    column: object
    states: [MUG, BOTTLE, HAMMER, SPRAY_BOTTLE, SALT_SHAKER, BOX]
    informs: task
    independent_of: [APPRH, RETRT]
    prior: 0.1          # Dirichlet pseudo-count per (task, object) entry

# Live inference (the filtered and fixed-lag beliefs of HHMM.online, hhmm stream and the
# live evaluation; offline smoothing keeps the weights above): the hand's nodes, which
# depend on the primitive only, count 3 times as much.  With the weights that suit
# smoothing, where the later frames confirm a change, a filter follows each change of
# primitive frames late (dev 1-16: 77 % of the filtered primitive errors fall within
# 10 frames after a true boundary).  Dev 1-16 (live table, means; offline unchanged;
# measured with the task hidden in training and the object pseudo-count 0.5):
# factor 1 (hand nodes): filtered task 0.797 / primitive 0.713, lag 0.5 s 0.867 / 0.908,
# latency median 0.90 s, some task never detected in 3 worlds, false switches 1.33 per
# sequence, ECE 0.058; 2: 0.804 / 0.730, 0.873 / 0.919, 0.78 s, 2 worlds, 1.36, 0.061;
# 3: 0.811 / 0.742, 0.878 / 0.922, 0.69 s, 1 world, 1.41, 0.059; 5: 0.816 / 0.759,
# 0.877 / 0.921, 0.68 s, 2 worlds, 1.51, 0.061.  Every node's weight times 3 instead:
# 0.815 / 0.752, 0.880 / 0.918, 0.82 s, 1 world, 1.76, 0.067 (the object's nodes,
# given the task, make the task's argmax flip); the object's nodes halved: 0.790 /
# 0.707, switches 1.22, some task never detected in 6 worlds.  Re-measured with the task
# labels given in training and the object pseudo-count 0.1 (dev 1-16, factors of the
# hand's motion / posture (hand_posture, grip_offset, closure) / object nodes; task /
# primitive filtered, task at lag 0.5 s, latency median, worlds with some task above
# 3 s or never, switches, ECE): 3 / 3 / 1 (kept) 0.828 / 0.745, 0.894, 0.73 s, 3,
# 1.48, 0.052; 1 / 1 / 1 0.813 / 0.716, 0.882, 0.93 s, 5, 1.46, 0.049; 2 / 3 / 1 0.822 /
# 0.732, 0.890, 0.77 s, 3, 1.48, 0.053; 5 / 3 / 1 0.831 / 0.761, 0.891, 0.71 s, 3, 1.58,
# 0.056; 8 / 3 / 1 0.833 / 0.777, 0.888, 0.68 s, 4, 1.72, 0.058; 3 / 1 / 1 0.826 /
# 0.745, 0.891, 0.77 s, 2, 1.55, 0.052; 3 / 8 / 1 0.829 / 0.746, 0.893, 0.69 s, 4, 1.42,
# 0.055; 3 / 3 / 2 0.826 / 0.750, 0.891, 0.81 s, 2, 1.67, 0.058; 3 / 3 / 0.5 0.819 /
# 0.741, 0.884, 0.68 s, 4, 1.35, 0.056: more weight on the hand buys primitive accuracy
# with switches, less on the object fewer switches with tasks never detected.  The
# switches come from tasks that share the object and the primitives up to the lift
# (1.12 of the 1.48 per sequence fall before the primitives tell the task apart); the
# committed label of the live evaluation (models.activity.live.committed_labels) holds
# a task until its belief reaches 0.5: 0.68 switches, task 0.801, latency 0.99 s.
online:
  weight_scale: {hand_height: 3, hand_travel: 3, hand_speed: 3, hand_turn: 3,
                 finger_motion: 3, closure_rate: 3, hand_approach: 3, hand_posture: 3,
                 grip_offset: 3, closure: 3}
