# Summary of the CSVs written by host-train/examples/dwell_ablation.rs: python3 ablation_summary.py FILE.csv...
import csv,statistics as st,sys
for p in sys.argv[1:]:
    R=list(csv.DictReader(open(p))); n=len(R)
    ci=lambda x:1.96*st.stdev(x)/n**.5
    print(p)
    for w in ["full","move","dwell","planner"]:
        d=[float(r['f1_'+w])-float(r['f1_planner']) for r in R]
        dd=[float(r['data_'+w])-float(r['data_planner']) for r in R]
        print("  %-8s f1 %.0f, vs planner %+.0f +- %.0f better %d; data %.0f, %+.0f +- %.0f; jain %.4f"%(w,st.mean(float(r['f1_'+w]) for r in R),st.mean(d),ci(d),sum(x>0 for x in d),st.mean(float(r['data_'+w]) for r in R),st.mean(dd),ci(dd),st.mean(float(r['jain_'+w]) for r in R)))
