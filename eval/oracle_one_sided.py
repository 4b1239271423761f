"""Oracle for issue #14: how near to the true surface a one-sided plane fit can bring the points
within 2δ of a sharp curve, given perfect segmentation (only points sampled from the same true
face), Gaussian weights σ = R/2, one pass. Scores the result with `crease eval` like the methods.

Usage (numpy and scipy; CMP is a compare_smoothing.py --out folder, which holds PART-K-clean.ply
and PART-K-n.ply; OUT is that run's crease output for the same case, whose other points are kept):
  RM=16 CREASE=target/release/crease python eval/oracle_one_sided.py PART K data/cad/val CMP OUT
Prints the near-edge D2M of the oracle and of OUT, divided by δ_clean once more than `crease eval`
does (compare the two as a ratio).
"""
import os, numpy as np, sys, subprocess
from scipy.spatial import cKDTree
part, noise, split, cmpdir = sys.argv[1:5]
outs = sys.argv[5:]
C = os.environ.get("CREASE", "target/release/crease")
TMP = os.environ.get("TMPDIR", "/tmp")
def xyz(ply):
    out = os.path.join(TMP, "oracle-" + ply.replace("/", "_") + ".xyz")
    subprocess.run([C, "convert", ply, out], check=True, capture_output=True)
    return np.loadtxt(out)
base = f"{cmpdir}/{part}-{noise}"
clean = xyz(base + "-clean.ply")[:, :3]
noisy = xyz(base + "-n.ply")[:, :3]
V=[];F=[]
for l in open(f"{split}/{part}.obj"):
    if l.startswith("v "): V.append([float(x) for x in l.split()[1:4]])
    elif l.startswith("f "): F.append([int(x.split("/")[0])-1 for x in l.split()[1:4]])
V=np.array(V);F=np.array(F)
A,B,Cc=V[F[:,0]],V[F[:,1]],V[F[:,2]]
N=np.cross(B-A,Cc-A); N/=np.linalg.norm(N,axis=1)[:,None]
D=(N*A).sum(1)
# curves
raw=open(f"{split}/{part}.curves.ply","rb").read()
h=raw.index(b"end_header\n")+11; hdr=raw[:h].decode()
nv=int(hdr.split("element vertex ")[1].split()[0]); ne=int(hdr.split("element edge ")[1].split()[0])
cv=np.frombuffer(raw[h:h+nv*24],dtype="<f8").reshape(nv,3)
ce=np.frombuffer(raw[h+nv*24:h+nv*24+ne*8],dtype="<i4").reshape(ne,2)
# densify curve segments to points for distance
pts=[]
for a,b in ce:
    p,q=cv[a],cv[b]; L=np.linalg.norm(q-p); k=max(2,int(L/0.02)+2)
    pts.append(p+(q-p)*np.linspace(0,1,k)[:,None])
cp=np.concatenate(pts)
tree=cKDTree(clean); dd,_=tree.query(clean,k=2); delta=dd[:,1].mean()
dcurve=cKDTree(cp).query(clean)[0]/delta
# label: triangle containing each clean point
lab=np.full(len(clean),-1)
for s in range(0,len(F),64):
    n=N[s:s+64]; a=A[s:s+64]; b=B[s:s+64]; c=Cc[s:s+64]
    dist=np.abs(clean@n.T-D[s:s+64])  # P x T
    cand=dist<1e-3*delta
    for t in range(n.shape[0]):
        idx=np.where(cand[:,t]&(lab<0))[0]
        if len(idx)==0: continue
        P=clean[idx]
        v0,v1,v2=b[t]-a[t],c[t]-a[t],P-a[t]
        d00,d01,d11=v0@v0,v0@v1,v1@v1; d20,d21=v2@v0,v2@v1
        den=d00*d11-d01*d01
        if abs(den)<1e-20: continue
        vv=(d11*d20-d01*d21)/den; ww=(d00*d21-d01*d20)/den
        ok=(vv>=-1e-4)&(ww>=-1e-4)&(vv+ww<=1+1e-4)
        lab[idx[ok]]=s+t
# plane groups of triangles
key=np.round(np.c_[N*1000, D/delta*10]).astype(np.int64)
_,grp=np.unique(key,axis=0,return_inverse=True); grp=grp.ravel()
pg=np.where(lab>=0,grp[np.maximum(lab,0)],-1)
R=float(os.environ.get("RM","8"))*delta; sig=R/2
nt=cKDTree(noisy)
near=np.where((dcurve<2)&(pg>=0))[0]
err=[];cnt=[];used=[];feet=[]
for i in near:
    js=np.array(nt.query_ball_point(noisy[i],R))
    js=js[(pg[js]==pg[i])]
    w=np.exp(-((noisy[js]-noisy[i])**2).sum(1)/(2*sig*sig))
    w[js==i]=0
    if w.sum()<1.0: continue
    m=(w[:,None]*noisy[js]).sum(0)/w.sum()
    X=noisy[js]-m; cov=(w[:,None]*X).T@X
    ev,evec=np.linalg.eigh(cov); n=evec[:,0]
    foot=noisy[i]-n*(n@(noisy[i]-m))
    feet.append(foot); used.append(i); t=lab[i]; err.append(abs(N[t]@foot-D[t])/delta); cnt.append((w.sum())**2/(w*w).sum())
err=np.array(err); near=np.array(used)
print(f"{part} {noise}: delta {delta:.3f}, near planar points {len(near)} of {(dcurve<2).sum()}, oracle one-sided plane (1 pass) mean {err.mean():.3f}δ, n_eff {np.mean(cnt):.0f}")
for o in outs:
    # D2M proxy: distance to own true plane for the same points (the output keeps order)
    q=xyz(o)[:len(clean),:3]
    t=lab[near]; e=np.abs((N[t]*q[near]).sum(1)-D[t])/delta
    print(f"   {o.split('/')[-1]}: own-plane dist mean {e.mean():.3f}δ")

if outs:
    q=xyz(outs[0])[:len(clean),:3].copy()
    q[near]=np.array(feet)
    np.savetxt(os.path.join(TMP, "oracle-o.xyz"),q,fmt="%.6f")
    import json
    def ev(path):
        j=json.loads(subprocess.run([C,"eval",path,"--reference",f"{split}/{part}.obj","--clean",base+"-clean.ply","--curves",f"{split}/{part}.curves.ply","--json"],capture_output=True,check=True).stdout)
        return j["features"]["bins"][0]["d2m_mean"]/j["features"]["delta_clean"] if "delta_clean" in j["features"] else j["features"]["bins"][0]["d2m_mean"]
    print("   D2M near: oracle-in-ours %.3f, ours %.3f"%(ev(os.path.join(TMP, "oracle-o.xyz")),ev(outs[0])))
