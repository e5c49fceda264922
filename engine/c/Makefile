# Reference C host for DeepAO shader packs: C99, system compiler, Debian's libepoxy + EGL.
CC ?= cc
CFLAGS ?= -O2 -std=c99 -Wall -Wextra -pedantic
LDLIBS = -lepoxy -lEGL -lm

deepao_host: deepao_host.c json.c json.h
	$(CC) $(CFLAGS) -o $@ deepao_host.c json.c $(LDLIBS)

clean:
	rm -f deepao_host
.PHONY: clean
