# Small and fast, the default: a first run finishes in minutes on 2 cores.
name: quick
train: 3
val: 3
test: 5
