#pragma once
// The in-memory Table (solvers/table.hpp) and the text helpers the file readers share.
#include <string>
#include <string_view>
#include <vector>

#include "solvers/table.hpp"

namespace cohort {

/// Helpers shared by the table readers and writers (sto.cpp, trc.cpp).
namespace table_io {

/// The whole file as text; InputError(path, 0, ...) when it cannot be opened.
std::string read_file(const std::string& path);
/// Writes text to a file; InputError when it cannot be written.
void write_file(const std::string& path, const std::string& text);
/// The file's lines without their end-of-line characters ("\n", "\r\n" or "\r"); a leading
/// UTF-8 byte-order mark is dropped.
std::vector<std::string_view> split_lines(std::string_view text);
/// Strips spaces, tabs and carriage returns at both ends.
std::string_view trim(std::string_view s);
/// Cells of a data line: split at every tab (empty cells kept) when the line has a tab,
/// else at runs of spaces; cells trimmed; a tab cell that still holds spaces is split again.
std::vector<std::string_view> split_cells(std::string_view line);
/// Cells of a label line: split at every tab (empty cells kept, each trimmed) when the line has
/// a tab, else at runs of spaces. Unlike split_cells, a tab-separated cell keeps its spaces.
std::vector<std::string_view> split_label_cells(std::string_view line);
/// Parses one number in OpenSim's spellings (1e-005, Inf, -infinity, NaN, nan, 1.#QNAN, +2).
bool parse_number(std::string_view cell, double& out);
/// Shortest text that reads back to exactly `v` ("NaN", "Inf", "-Inf" for non-finite).
std::string format_number(double v);
/// Lowercase copy.
std::string lower(std::string_view s);

}  // namespace table_io

}  // namespace cohort
