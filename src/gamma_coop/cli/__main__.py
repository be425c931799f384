from gamma_coop.cli import main

main()
