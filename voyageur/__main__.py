from voyageur.cli import main

main()
