# Summary of the CSVs written by host-train/examples/dwell_log.rs: python3 dwell_log_summary.py FILE.csv...
import csv,sys,statistics as st
def load(p):
    return list(csv.DictReader(open(p)))
def corr(a,b):
    ma,mb=st.mean(a),st.mean(b)
    sa=sum((x-ma)**2 for x in a)**.5; sb=sum((y-mb)**2 for y in b)**.5
    return sum((x-ma)*(y-mb) for x,y in zip(a,b))/(sa*sb)
for p in sys.argv[1:]:
    R=load(p)
    g=[float(r['f1'])-float(r['planner_f1']) for r in R]
    gd=[float(r['data'])-float(r['planner_data']) for r in R]
    s=[float(r['log4_scale']) for r in R]
    lo=[float(r['longer']) for r in R]; sh=[float(r['shorter']) for r in R]
    h=[float(r['holds']) for r in R]; ph=[float(r['planner_holds']) for r in R]
    pj=[float(r['planner_jain']) for r in R]
    print(p)
    print(" mean log4 scale %.3f (scale %.2f), sd across layouts %.3f; slots longer %.3f shorter %.3f"%(st.mean(s),4**st.mean(s),st.pstdev(s),st.mean(lo),st.mean(sh)))
    print(" holds policy %.2f planner %.2f"%(st.mean(h),st.mean(ph)))
    print(" f1 gain %.0f, better on %d; data gain %.0f"%(st.mean(g),sum(x>0 for x in g),st.mean(gd)))
    print(" r(gain, log4 scale) %.2f  r(gain, planner jain) %.2f  r(scale, planner jain) %.2f r(datagain, scale) %.2f r(gain, planner holds) %.2f"%(corr(g,s),corr(g,pj),corr(s,pj),corr(gd,s),corr(g,ph)))
    # quartiles by scale
    idx=sorted(range(len(R)),key=lambda i:s[i]); q=len(R)//4
    for k in range(4):
        I=idx[k*q:(k+1)*q]
        print("  scale quartile %d: log4 %.3f gain %.0f win %.0f%% data gain %.0f planner jain %.3f planner holds %.1f"%(k+1,st.mean(s[i] for i in I),st.mean(g[i] for i in I),100*sum(g[i]>0 for i in I)/len(I),st.mean(gd[i] for i in I),st.mean(pj[i] for i in I),st.mean(ph[i] for i in I)))
