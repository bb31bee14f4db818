// The fusiondepth program (apps/fusiondepth.cpp holds it).
#include "commands.h"

int main(int argc, char** argv) { return fd::apps::run_cli(argc, argv); }
