import json, math, os, sys
import os.path
# python3 summary.py [NAME EVALUATE.json [PLANNER]]: the flights
# NAME-SEED.json of a learned blob (default any-layout, the 96-episode blob
# of the morning of 2026-12-21) beside PLANNER-SEED.json (default planner,
# the flights of 2026-12-21 morning; planner2 those of its evening), and
# what `evaluate` predicts for it (EVALUATE.json: one policy's `evaluate
# --out`, or its first; default evaluate.json)
R = os.path.dirname(os.path.abspath(__file__))
ev = json.load(open(f'{R}/evaluate.json'))
pred = {os.path.basename(x['policy']).replace('.bin', ''): {e['seed']: e for e in x['episodes']} for x in ev}
LEARNED = sys.argv[1] if len(sys.argv) > 1 else 'any-layout'
if len(sys.argv) > 2:
    e2 = json.load(open(sys.argv[2]))
    e2 = e2[0] if isinstance(e2, list) else e2  # one policy: an object
    pred[LEARNED] = {e['seed']: e for e in e2['episodes']}
PLANNER = sys.argv[3] if len(sys.argv) > 3 else 'planner'
pred[PLANNER] = pred['planner']
keys = ['f1_cumulative', 'total_data_bits', 'final_jain', 'worst_share', 'f2', 'border_slots', 'f1_per_slot']
flown = {}
for name in [LEARNED, PLANNER]:
    flown[name] = {}
    for s in range(7, 15):
        p = f'{R}/{name}-{s}.json'
        if os.path.exists(p):
            d = json.load(open(p))
            flown[name][s] = d['flown'] | {'refused': d['refused_actions'], 'late': d['late_slots'], 'outcome': d['outcome']}
def mean(xs): return sum(xs) / len(xs)
def ci(xs):
    m = mean(xs); n = len(xs)
    if n < 2: return 0.0
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    return 2.365 * sd / math.sqrt(n) if n == 8 else 1.96 * sd / math.sqrt(n)
seeds = sorted(set(flown[LEARNED]) & set(flown[PLANNER]))
print('seeds flown by both:', seeds)
for name in [LEARNED, PLANNER]:
    f = flown[name]
    row = [f'{name:10s}']
    for k in keys:
        xs = [f[s][k] for s in seeds]
        row.append(f'{k} {mean(xs):.4g}')
    pr = [pred[name][s]['f1_cumulative'] for s in seeds]
    fl = [f[s]['f1_cumulative'] for s in seeds]
    row.append(f'vs evaluate {100*(mean(fl)/mean(pr)-1):+.1f} % (evaluate {mean(pr):.0f})')
    row.append('refused %d late %d' % (sum(f[s]['refused'] for s in seeds), sum(f[s]['late'] for s in seeds)))
    print(' | '.join(row))
for k in ['f1_cumulative', 'total_data_bits', 'final_jain', 'worst_share', 'f2', 'border_slots']:
    d = [flown[LEARNED][s][k] - flown[PLANNER][s][k] for s in seeds]
    better = sum(x > 0 for x in d) if k not in ('f2', 'border_slots') else sum(x < 0 for x in d)
    print(f'paired {k}: {mean(d):+.4g} +- {ci(d):.3g}, learned better on {better} of {len(d)}; per seed', ' '.join(f'{x:+.4g}' for x in d))
for s in seeds:
    a, p = flown[LEARNED][s], flown[PLANNER][s]
    print(s, LEARNED + ' f1 %.0f (eval %.0f) data %.0f jain %.3f border %d | planner f1 %.0f (eval %.0f) data %.0f jain %.3f border %d' % (
        a['f1_cumulative'], pred[LEARNED][s]['f1_cumulative'], a['total_data_bits'], a['final_jain'], a['border_slots'],
        p['f1_cumulative'], pred[PLANNER][s]['f1_cumulative'], p['total_data_bits'], p['final_jain'], p['border_slots']))
