"""``python -m sb3_po2pe.zoo train|enjoy|record_video|plot_train|all_plots|plot_from_file ...``"""

from sb3_po2pe.zoo.cli import main

main()
