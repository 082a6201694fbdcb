import cProfile, pstats, sys
from rad_envs.train import buttons_rooms as T, letter as L
which = sys.argv[1]
if which == "br":
    c = T.ButtonsRoomsPPOConfig(total_frames=4096*3, eval_every=10**9, eval_episodes=4)
    f = lambda: T.train(c)
else:
    c = L.LetterPPOConfig(total_frames=2048*4, eval_every=10**9, eval_episodes=4)
    f = lambda: L.train(c, ood=False)
pr = cProfile.Profile(); pr.enable(); r = f(); pr.disable()
print(r.profile, r.curve[-1]["frames_per_s"])
pstats.Stats(pr).sort_stats("cumulative").print_stats(35)
