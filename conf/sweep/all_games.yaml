# @package _global_
# All 50 games of the paper's Table 2 (their ALE ids: es_atari/atari/data/games.csv, provenance in
# analysis/reference/README.md), 3 seeds each, at the selected budget (default: local).
#   python -m es_atari +sweep=all_games                     # 150 jobs, one after another
#   python -m es_atari +sweep=all_games budget=smoke        # a quick pass over every game
#   python -m es_atari +sweep=all_games seed=0,1,2,3,4      # more seeds
#   python -m es_atari +sweep=all_games game=Pong,Breakout  # a subset
# Jobs land in runs/sweeps/all_games/<budget>/<Game>/seed=<n>: running the same sweep again
# skips finished jobs, resumes unfinished ones and starts missing ones.
hydra:
  mode: MULTIRUN
  sweep:
    dir: runs/sweeps/all_games/${budget.name}
    subdir: ${slug:${game}}/seed=${seed}
  sweeper:
    params:
      game: Amidar,Assault,Asterix,Asteroids,Atlantis,BankHeist,BattleZone,BeamRider,Berzerk,Bowling,Boxing,Breakout,Centipede,ChopperCommand,CrazyClimber,DemonAttack,DoubleDunk,Enduro,FishingDerby,Freeway,Frostbite,Gopher,Gravitar,IceHockey,Kangaroo,Krull,MontezumaRevenge,NameThisGame,Phoenix,Pitfall,Pong,PrivateEye,Qbert,Riverraid,RoadRunner,Robotank,Seaquest,Skiing,Solaris,SpaceInvaders,StarGunner,Tennis,TimePilot,Tutankham,UpNDown,Venture,VideoPinball,WizardOfWor,YarsRevenge,Zaxxon
      seed: 0,1,2
