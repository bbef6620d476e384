// Marker names matched to the model's by their normal form.
#include "solvers/marker_names.hpp"

#include <gtest/gtest.h>

#include <algorithm>

#include "model/osim_reader.hpp"

using namespace cohort;

TEST(MarkerNames, NormalFormsOfTheUsualSpellings) {
  EXPECT_EQ(marker_name_key("Subject01:R_ASIS"), "rasis");
  EXPECT_EQ(marker_name_key("r.asis"), "rasis");
  EXPECT_EQ(marker_name_key("RightASIS"), "rasis");
  EXPECT_EQ(marker_name_key("Left Heel"), "lheel");
  EXPECT_EQ(marker_name_key("R.Knee.Lat"), "rkneelat");
}

TEST(MarkerNames, UniqueMatchesAreRenamedAndAmbiguousOnesLeftAlone) {
  const Model m = read_osim(std::string(COHORT_SOURCE_DIR) + "/datasets/models/upper_limb.osim");
  // the model has R_ACR, R_EL, R_EM, IJ, C7, ...
  const std::vector<std::string> data = {"P3:r_acr", "R.EL", "IJ", "Right-EM", "c7", "C 7", "XYZ"};
  auto renames = match_marker_names(m, data);
  std::sort(renames.begin(), renames.end());
  const std::vector<std::pair<std::string, std::string>> expected = {
      {"P3:r_acr", "R_ACR"}, {"R.EL", "R_EL"}, {"Right-EM", "R_EM"}};
  EXPECT_EQ(renames, expected);  // "c7" and "C 7" both claim C7: neither is renamed; IJ is already right
}
