# The paper's two experiments as one suite, unchanged: the same configs, the same hashes.
purpose: "The paper's experiments: G1 stationary (exp1) and G1 then the chains reversed (exp2)"
tasks:
  exp1: {config: ../exp1.yaml}
  exp2: {config: ../exp2.yaml}
