// cohort: musculoskeletal simulation over a whole motion-capture experiment.
//
// Before anything else, main() tells glibc's allocator to keep the memory a run frees: a
// `cohort run-tool` reads a model and a trial and writes a few files, and with the default
// settings every buffer above 128 kB (file texts, XML trees, output strings) is a fresh mmap
// that is unmapped when freed, and the top of the heap is returned to the system at each free
// over 128 kB, so the next phase faults the same amount of memory in again, page by page. Kept,
// the memory is reused: a ScaleTool run of gait2354 takes about 30% fewer page faults (each a
// few µs, more inside virtual machines). Peak memory is unchanged (what is kept is what the
// run used at its peak); batch workers allocate in their threads' arenas as before.
#include <malloc.h>

#include "pipeline/cli.hpp"

int main(int argc, char** argv) {
  // buffers of up to 32 MB from the heap, not from their own mmap (32 MB is glibc's limit)
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  // the heap's top returned to the system only above 256 MB free
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  return cohort::run_cli(argc, argv);
}
