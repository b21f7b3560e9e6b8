# AIMA's umbrella world (Russell & Norvig, sec. 15.1) as a two-node DBN.
kind: dbn
name: umbrella
nodes:
  Rain:
    type: discrete
    states: [no, yes]
    parents: []
    previous: [Rain]
    initial: {table: [0.5, 0.5]}
    cpd: {table: [[0.7, 0.3], [0.3, 0.7]]}
  Umbrella:
    type: discrete
    states: [no, yes]
    parents: [Rain]
    cpd: {table: [[0.8, 0.2], [0.1, 0.9]]}
