# The 2-level HHMM of tests/data/bnt (computed with Murphy's Bayes Net Toolbox,
# mk_hhmm with Ops = [Q1 Q2]): two top states, three bottom states shared by both, no
# top-level finish flag, 4 discrete symbols emitted given the pair (Q1, Q2).
# tests/test_hhmm.py checks log-likelihoods, smoothed and filtered marginals, Viterbi
# paths and a 5-iteration EM trace against BNT's numbers.
kind: hhmm
name: bnt_reference
description: BNT disc_F1off case (tests/data/bnt/disc_F1off_input.json)
levels:
  - name: Q1
    states: [k0, k1]
    start: [0.6, 0.4]                      # pi1: P(Q1_1)
    transitions: [[0.3, 0.7], [0.6, 0.4]]  # A1: after the bottom level finished
  - name: Q2
    states: [j0, j1, j2]
    models:
      k0:
        children: [j0, j1, j2]
        start: [0.8, 0.15, 0.05]           # pi2[k0], slice 1 and restarts
        transitions: [[0.6, 0.3, 0.1], [0.1, 0.6, 0.3], [0.2, 0.2, 0.6]]
        end: [0.05, 0.1, 0.4]              # term2[k0]
      k1:
        children: [j0, j1, j2]
        start: [0.1, 0.2, 0.7]
        transitions: [[0.5, 0.1, 0.4], [0.3, 0.5, 0.2], [0.1, 0.3, 0.6]]
        end: [0.3, 0.05, 0.2]
observations:
  O:
    type: discrete
    states: [o0, o1, o2, o3]
    column: O
    depends_on: [Q1, Q2]
    cpd:
      table:                               # B[k][j][o], rows (Q1, Q2) row-major
        - [0.7, 0.1, 0.1, 0.1]
        - [0.1, 0.7, 0.1, 0.1]
        - [0.1, 0.1, 0.4, 0.4]
        - [0.1, 0.1, 0.7, 0.1]
        - [0.25, 0.25, 0.25, 0.25]
        - [0.4, 0.1, 0.1, 0.4]
