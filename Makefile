# The README's two commands, plus setup alone. Each runs scripts/setup.sh first, which takes
# seconds when nothing changed.
.PHONY: setup demo test
setup:
	./scripts/setup.sh
demo:
	./scripts/demo.sh
test:
	./scripts/test.sh
