"""Defaults that several stages and the command line share, in a module that imports nothing
(the CLI reads them before it loads torch)."""

# Evaluator-guided sampling: propose DEFAULT_OVERSAMPLE x K, plan to the K the evaluator ranks
# best. Chosen on the validation objects (`fpte eval --objects val --scenes 100 --strategies
# fpte --oversample 1|4`, docs/experiments.md): FPTE 86/100 against 85/100 at 1, and abstaining
# below 0.9 kept 98.8 % success at 80 % coverage against 97.3 % at 74 %, for about 40 ms more
# sampling and scoring at K = 64.
DEFAULT_OVERSAMPLE = 4
