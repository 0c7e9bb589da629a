# Builds the robot harness against Debian's libsimavr (apt: simavr libsimavr-dev libelf-dev).
# make OUT=<dir>  ->  <dir>/robot_sim (renamed into place: a running harness is not disturbed)
OUT ?= .
CFLAGS ?= -O2 -g -Wall -Wextra -Wno-unused-parameter
$(OUT)/robot_sim: robot_sim.c
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS) $(shell pkg-config --cflags simavr) -o $@.$$$$.tmp $< \
		$(shell pkg-config --libs simavr) -lelf -lutil -lm && mv -f $@.$$$$.tmp $@
