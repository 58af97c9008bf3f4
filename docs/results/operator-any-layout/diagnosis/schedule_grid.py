# The planner with its leave fraction on a fixed schedule (4^s_q times its
# own in quarter q of the episode; host-train/examples/scheduled_dwell.rs),
# 135 schedules on 100 tuning layouts (placement seeds 2 000 000..), 5
# episodes each, ranked by cumulative f1 + total data. Run from the
# repository root after `cargo build --release -p aerocharge-train --examples`.
import csv,subprocess,itertools,statistics as st,sys
res=[]
L,S,K=100,2000000,5
for s1,s2,s3,s4 in itertools.product([0,0.15,0.3,0.45,0.6],[0,0.15,0.3],[0,0.1,0.2],[-0.2,0,0.2]):
    sch="%g,%g,%g,%g"%(s1,s2,s3,s4)
    subprocess.run(["./target/release/examples/scheduled_dwell","policies/any-layout-scenario.toml",str(L),str(S),str(K),sch,"/tmp/g.csv"],check=True,capture_output=True)
    R=list(csv.DictReader(open("/tmp/g.csv")))
    f1=st.mean(float(r['f1']) for r in R); d=st.mean(float(r['data']) for r in R); j=st.mean(float(r['jain']) for r in R)
    res.append((f1+d,f1,d,j,sch))
res.sort(reverse=True)
base=[r for r in res if r[4]=="0,0,0,0"][0]
print("planner",base)
print("f1+data f1 data jain schedule")
for r in res: print("%.0f %.0f %.0f %.4f %s"%r)
