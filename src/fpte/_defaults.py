"""Defaults that several stages and the command line share, in a module that imports nothing
(the CLI reads them before it loads torch)."""

# Evaluator-guided sampling: propose DEFAULT_OVERSAMPLE x K, plan to the K the evaluator ranks
# best. Chosen on the validation objects (`fpte eval --objects val --scenes 100 --strategies
# fpte --oversample 1|4`, docs/experiments.md): FPTE 86/100 against 85/100 at 1, and abstaining
# below 0.9 kept 98.8 % success at 80 % coverage against 97.3 % at 74 %, for about 40 ms more
# sampling and scoring at K = 64.
DEFAULT_OVERSAMPLE = 4

# Grasp targets proposed and planned per decision: the paper's real-world K = 512. Chosen on the
# validation objects (`fpte eval --objects val --scenes 100 --strategies fpte --seed 0 --k K`,
# docs/experiments.md, "How many targets"): FPTE 49/100 at K = 64 (the default until 0.26.0),
# 51/100 at 192 and 57/100 at 512 (10 scenes lifted only at 512, 2 only at 64; McNemar p =
# 0.04), for a decision of about 0.94 s instead of 0.2 s on a 2-core CPU (docs/planning.md).
DEFAULT_K = 512

# The generator that fpte demo, fpte eval, fpte grasp and EvalConfig use unless told: the
# shipped diffusion generator distilled to 8 sampling steps. Chosen on the validation objects
# (`fpte eval --objects val --scenes 100 --strategies fpte,traditional,plan-all-reached
# --generator diffusion|diffusion_d8`, docs/models.md): FPTE 91/100 against the 29-step
# teacher's 90/100, sampling 3.8-4x faster (86 against 330 ms at K = 512 on a 2-core AMD EPYC).
# The teacher stays shipped as `diffusion`.
DEFAULT_GENERATOR = "diffusion_d8"

# A user's mesh: mass = density x volume (kg/m^3), as the built-in objects' default density
DEFAULT_MESH_DENSITY = 500.0
