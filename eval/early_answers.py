#!/usr/bin/env python3
"""Early answers seen by Python's urllib: a server with a full queue (workers 0, capacity 1),
one upload that fills it, then three more of the same file. Each line shows the status (and
Retry-After) the client read, or the error it got instead.

Usage: eval/early_answers.py BINARY CLOUD.ply
"""
import sys, urllib.request, urllib.error, subprocess, time, os, tempfile, json
binary=sys.argv[1]; big=sys.argv[2]
d=tempfile.mkdtemp()
p=subprocess.Popen([binary,'serve','--addr','127.0.0.1:0','--data-dir',d,'--workers','0','--queue-capacity','1'],stdout=subprocess.PIPE,stderr=subprocess.DEVNULL)
url=p.stdout.readline().decode().strip().split()[-1]
body=open(big,'rb').read()
def post():
    req=urllib.request.Request(url+'/v1/jobs?pipeline=normals',data=body,headers={'content-type':'application/ply'})
    try:
        r=urllib.request.urlopen(req); return r.status, None
    except urllib.error.HTTPError as e:
        return e.code, e.headers.get('Retry-After')
    except Exception as e:
        return 'error', repr(e)[:80]
print('first', post())
for i in range(3): print('full', post())
p.kill()
