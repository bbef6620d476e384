// cohort: musculoskeletal simulation over a whole motion-capture experiment.
#include "pipeline/cli.hpp"

int main(int argc, char** argv) { return cohort::run_cli(argc, argv); }
