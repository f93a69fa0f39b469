"""python weights_digest.py CKPT.pt ...: a sha256 digest of each individual checkpoint's nets and Adam moments."""
import sys, torch, hashlib, io
def digest(path):
    s = torch.load(path, weights_only=True)
    st = s["learner"] if "learner" in s else s
    h = hashlib.sha256()
    for net in ("actor", "actor_target", "critic", "critic_target"):
        if net in st:
            for k, v in st[net].items():
                h.update(k.encode()); h.update(v.detach().cpu().numpy().tobytes())
    for opt in ("actor_opt", "critic_opt"):
        if opt in st:
            for i, stt in sorted(st[opt]["state"].items()):
                h.update(stt["exp_avg"].numpy().tobytes()); h.update(stt["exp_avg_sq"].numpy().tobytes())
    return h.hexdigest()[:16], list(s.keys())[:8]
for p in sys.argv[1:]:
    print(p, digest(p))
