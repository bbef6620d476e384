#pragma once
// The command line (DESIGN.md §4): parses arguments and runs one subcommand.
#include <iosfwd>

namespace cohort {

/// Exit codes: 0 all done; 1 some trials failed; 2 bad command line, manifest or input.
int run_cli(int argc, char** argv);

/// `cohort inspect MODEL.osim`: what a model holds, written to `out`.
int inspect_model(const char* path, std::ostream& out, std::ostream& err);

}  // namespace cohort
