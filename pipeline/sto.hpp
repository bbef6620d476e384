#pragma once
// OpenSim's .sto/.mot tables: read every header style OpenSim writes or reads, write the
// version=1 style that every OpenSim version reads.
//
// Reading. The header runs to the line `endheader`; each line is trimmed (trailing tabs are
// common). The first line is the table's name unless it holds '=' (then it is a key=value
// line) or starts with `name ` (legacy). Other lines are:
//   key=value            -> metadata (version, nRows, nColumns, inDegrees, DataType,
//                           OpenSimVersion, ...), the key a single token
//   legacy `key value`   -> metadata, for OpenSim's SIMM keys: name, datacolumns, datarows,
//                           range, otherdata, units, nr, nc, wrap, event, enforce_loops,
//                           enforce_constraints, calc_derivatives
//   anything else        -> header_text (free text, `# SIMM Motion File Header:` comments)
// The label line follows `endheader` (blank lines skipped), tab-separated (or space-separated
// when it has no tab); its first label is the time column whatever its name. Data rows are
// split the same way; an empty cell or NaN is stored as NaN.
//
// Degrees (as OpenSim's Storage decides): `inDegrees=yes|y` (case-insensitive) is degrees, any
// other value radians; without that line, an unversioned header's "Angles are in degrees." /
// "Angles are in radians." line decides; failing that, an unversioned .mot file (SIMM motion,
// no `version=` line) is in degrees, and everything else in radians.
//
// Counts: nRows/datarows and nColumns/datacolumns that disagree with the data do not stop the
// reader: it follows the data and records a warning in Table::warnings. A data row with fewer
// or more cells than there are labels, or a cell that is not a number, is an InputError with
// the file, the line and the column.
#include <string>

#include "pipeline/table.hpp"

namespace cohort {

/// Reads a .sto or .mot file. InputError (file, line, what) on a missing file or bad content.
Table read_sto(const std::string& path);

/// Parses .sto/.mot text; `path` names it in errors and its extension (.mot) takes part in the
/// degrees rule above. The returned table's `file` is `path`.
Table parse_sto(const std::string& text, const std::string& path);

/// The text of `table` in OpenSim's version=1 style: name line, version=1, nRows, nColumns,
/// inDegrees=yes|no, the other key=value metadata (not the counts, not legacy SIMM keys, not
/// DataType/OpenSimVersion), the free header text, `endheader`, the tab-separated labels
/// (time first) and one tab-separated row per time. Numbers are written in the shortest form
/// that reads back to the same double (round-trip exact, up to 17 significant digits), NaN
/// as "NaN". OpenSim writes "%16.8lf" by default, which loses digits; we keep them.
std::string format_sto(const Table& table);

/// Writes format_sto(table) to `path`; InputError when the file cannot be written.
void write_sto(const Table& table, const std::string& path);

}  // namespace cohort
