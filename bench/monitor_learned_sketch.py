import time, numpy as np
from slipkb.service.engine.snapshot import load_snapshot
from slipkb.detectors.sim.simulator import trial_specs, simulate_trial
from slipkb.detectors.calibration.space_learning import learn_space
from slipkb.detectors.evaluation.space_score import score_trials, check_apart
from slipkb.detectors.evaluation.evaluate import TRUE_CONTEXT
t0=time.time()
kb = load_snapshot().kb
tr = trial_specs(6, 1); va = trial_specs(2, 5); te = trial_specs(4, 3)
check_apart(tr, te, 1, 3)
train = [simulate_trial(s) for s in tr]; val = [simulate_trial(s) for s in va]; test = [simulate_trial(s) for s in te]
L = learn_space(train, TRUE_CONTEXT, kb.conceptual_space, validation=val)
print(dict(L.source), time.time()-t0)
for dwell in (0.2, 0.1, 0.0):
    for name, sp in (("shipped", kb.conceptual_space), ("learned", L.space)):
        r = score_trials(sp, test, TRUE_CONTEXT, dwell)
        print(dwell, name, {s.context: round(s.recall, 3) for s in r.per_context() if s.true})
open("/tmp/monwork/learned.ttl","w").write(L.turtle(["test"]))
print(time.time()-t0)
