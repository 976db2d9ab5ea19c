import sys, struct, numpy as np
def sections(path):
    b = open(path,'rb').read()
    cnt = struct.unpack_from('<I', b, 12)[0]
    out = {}
    for k in range(cnt):
        tag, crc, off, size = struct.unpack_from('<4sIQQ', b, 32 + 24*k)
        out[tag.decode()] = b[off:off+size]
    return out
def load(path):
    s = sections(path)
    # HEAD: n at offset 8? find n from PTCH size with m from FPRT? use EMIT: n x 12
    n = len(s['EMIT'])//12
    pt = np.frombuffer(s['PTCH'][:56*n], dtype=np.uint8).reshape(n,56)
    f = pt[:, :52].copy().view('<f4').reshape(n,13)
    area, alb = f[:,6], f[:,7:10]
    rv = s['RECV']; R = struct.unpack_from('<I', rv, 4)[0]
    rr = np.frombuffer(rv[52:52+60*R], dtype=np.uint8).reshape(R,60).copy()
    rf = rr[:, :36].view('<f4').reshape(R,9)
    return area, alb, rf[:,6:9]
ref = load(sys.argv[1])
for p in sys.argv[2:]:
    v = load(p)
    for name, i in (('patches',1),('receivers',2)):
        a, b = ref[i], v[i]
        assert a.shape == b.shape, (a.shape, b.shape)
        d = np.abs(b - a) / np.maximum(a, 1e-3)
        w = ref[0] if name == 'patches' else np.ones(len(a))
        mean = (d.mean(axis=1) * w).sum() / w.sum()
        print(f"{p} {name}: mean rel albedo diff {100*mean:.3f}%  p99 {100*np.percentile(d.max(axis=1),99):.2f}%  max {100*d.max():.2f}%  mean albedo ratio {b.mean(axis=0)/a.mean(axis=0)}")
    da = np.abs(v[0]-ref[0])/ref[0]
    print(f"{p} patch area: mean rel diff {100*da.mean():.3f}% max {100*da.max():.2f}%")
