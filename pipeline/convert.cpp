#include "pipeline/convert.hpp"

#include <filesystem>

#include "model/error.hpp"
#include "pipeline/sto.hpp"

namespace cohort {

namespace fs = std::filesystem;

void parse_plate_body(const std::string& text, std::map<int, std::string>& into) {
  const std::size_t eq = text.find('=');
  double plate = 0;
  if (eq == std::string::npos || !table_io::parse_number(text.substr(0, eq), plate) || plate < 1 ||
      plate != static_cast<int>(plate) || table_io::trim(text.substr(eq + 1)).empty())
    throw InputError("--plate", 0, "'" + text + "': expected PLATE=BODY, e.g. 1=calcn_r (plates count from 1)");
  into[static_cast<int>(plate)] = std::string(table_io::trim(text.substr(eq + 1)));
}

ConvertReport convert_c3d(const std::string& path, const ConvertOptions& o) {
  ConvertReport rep;
  const C3dFile c3d = read_c3d(path);
  rep.warnings = c3d.warnings;
  const std::string stem = fs::path(path).stem().string();
  std::error_code ec;
  fs::create_directories(o.out_dir, ec);
  if (ec) throw InputError(o.out_dir, 0, "cannot create the output folder: " + ec.message());
  const fs::path dir(o.out_dir);

  // markers
  const MarkerTable markers = c3d_markers(c3d, o.import);
  if (markers.num_markers() > 0) {
    const std::string p = (dir / (stem + ".trc")).string();
    write_trc(markers, p);
    rep.outputs.push_back(p);
  }

  // force plates
  if (!c3d.plates.empty()) {
    for (const auto& [plate, body] : o.import.plate_bodies)
      if (plate > static_cast<int>(c3d.plates.size()))
        throw InputError(path, 0, "--plate " + std::to_string(plate) + "=" + body + ": the file has " +
                                      std::to_string(c3d.plates.size()) + " force plates");
    const std::vector<PlateLoads> loads = plate_loads(c3d, o.import, &rep.warnings);
    rep.plate_bodies = assign_plates(c3d, loads, markers, o.import);
    const Table grf = grf_table(c3d, loads);
    const std::string mot = (dir / (stem + "_grf.mot")).string();
    write_sto(grf, mot);
    rep.outputs.push_back(mot);
    const ExternalLoads el = c3d_external_loads(rep.plate_bodies, grf, mot, stem);
    const std::string xml = (dir / (stem + "_grf.xml")).string();
    table_io::write_file(xml, format_external_loads(el));
    rep.outputs.push_back(xml);
    for (std::size_t i = 0; i < rep.plate_bodies.size(); ++i)
      if (rep.plate_bodies[i].empty())
        rep.warnings.push_back("force plate " + std::to_string(i + 1) + " is never loaded above the threshold; "
                               "no ExternalForce for it");
  }

  // other analog channels (EMG)
  const Table emg = analog_table(c3d, o.emg_channels);
  if (emg.cols() > 0) {
    const std::string p = (dir / (stem + "_emg.sto")).string();
    write_sto(emg, p);
    rep.outputs.push_back(p);
  }
  return rep;
}

}  // namespace cohort
