from sb3_crossq_loco.onrobot.cli import main

main()
