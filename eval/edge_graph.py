"""The edge graph of `crease edges` (default method) on generated parts, scored against their exact curves.

Usage: python eval/edge_graph.py CREASE DIR PART[,PART...] NOISE[,NOISE...] TAG
  Inputs follow eval_features: 20,000 area samples (seed 1), noise along the normals in δ of the
  clean sample, PCA normals from `crease normals`; made once under /tmp/epw and reused.
Prints per noise level: the share of graph vertices within 1δ of a curve, the share of curve
length within 2δ of the graph (means, worst, parts meeting issue #14's targets), the share of
the graph's segment length within 1.5δ of a curve (wrong joins lower it), and the share of its
length in segments over 3δ. Needs numpy, scipy, plyfile.
"""
import sys, os, subprocess, json, numpy as np
from plyfile import PlyData
from scipy.spatial import cKDTree
if len(sys.argv) != 6:
    sys.exit(__doc__)
C=sys.argv[1]; D=sys.argv[2]; parts=sys.argv[3].split(','); noises=sys.argv[4].split(','); tag=sys.argv[5]; out='/tmp/epw'
os.makedirs(out, exist_ok=True)
for noise in noises:
    P=[];Cv=[];SP=[];LONG=[]
    for p in parts:
        b=f'{out}/{p}-{noise}'
        if not os.path.exists(b+'-n.ply'):
            subprocess.run([C,'sample',f'{D}/{p}.obj','-o',b+'-c.ply','--points','20000','--noise','0','--seed','1','-q'],check=True)
            subprocess.run([C,'sample',f'{D}/{p}.obj','-o',b+'-g.ply','--points','20000','--noise',noise,'--seed','1','-q'],check=True)
            subprocess.run([C,'convert',b+'-g.ply',b+'.bin','--out-layout','xyz'],check=True)
            subprocess.run([C,'normals',b+'.bin','-o',b+'-n.ply','-q'],check=True)
        subprocess.run([C,'edges',b+'-n.ply','-o',b+f'-{tag}.ply','-q'],check=True,capture_output=True)
        delta=json.loads(subprocess.run([C,'info',b+'-c.ply','--json'],capture_output=True,text=True).stdout)['delta']
        c=PlyData.read(f'{D}/{p}.curves.ply'); V=np.c_[c['vertex']['x'],c['vertex']['y'],c['vertex']['z']]; E=np.c_[c['edge']['vertex1'],c['edge']['vertex2']]
        S=[]
        for i,j in E:
            a,bb=V[i],V[j]; n=max(1,int(np.ceil(np.linalg.norm(bb-a)/(0.2*delta)))); t=(np.arange(n)+0.5)/n; S.append(a+(bb-a)*t[:,None])
        S=np.vstack(S)
        g=PlyData.read(b+f'-{tag}.ply'); gv=np.c_[g['vertex']['x'],g['vertex']['y'],g['vertex']['z']]; ge=np.c_[g['edge']['vertex1'],g['edge']['vertex2']]
        mids=np.vstack([gv[ge[:,0]]+(gv[ge[:,1]]-gv[ge[:,0]])*k/4 for k in range(5)]) if len(ge) else gv
        cov=(cKDTree(mids).query(S)[0]<2*delta).mean() if len(mids) else 0
        prec=(cKDTree(S).query(gv)[0]<delta).mean() if len(gv) else 0
        P.append(prec); Cv.append(cov)
        if len(ge):
            a=gv[ge[:,0]]; bb=gv[ge[:,1]]; L=np.linalg.norm(bb-a,axis=1); n=np.maximum(1,np.ceil(L/(0.5*delta)).astype(int))
            segpts=np.vstack([a[i]+(bb[i]-a[i])*((np.arange(n[i])+0.5)/n[i])[:,None] for i in range(len(a))]); w=np.repeat(L/n, n)
            ds=cKDTree(S).query(segpts)[0]
            SP.append((w*(ds<1.5*delta)).sum()/w.sum()); LONG.append(L[L>3*delta].sum()/L.sum())
    tp,tc=(0.7,0.9) if float(noise)==0 else (0.5,0.8)
    print(f'{tag} noise {noise}: precision {np.mean(P):.3f} (min {min(P):.2f}, {sum(x>=tp for x in P)}/{len(P)}), coverage {np.mean(Cv):.3f} (min {min(Cv):.2f}, {sum(x>=tc for x in Cv)}/{len(Cv)}), both {sum(a>=tp and b>=tc for a,b in zip(P,Cv))}, segment length within 1.5δ {np.mean(SP):.3f} (min {min(SP):.2f}), length in segments >3δ {np.mean(LONG):.3f}', flush=True)
