#pragma once
// Small helpers shared by the mesh readers: whole-file reads with errors naming the file, image
// type sniffing, and locale-independent number parsing for the text formats.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace pup::io {

// The whole file; throws "[where] 'path': cannot open ..." naming the OS error.
std::vector<uint8_t> read_file_bytes(const std::string& path, const std::string& where);

// Lower-case extension with the dot (".glb"), or "" when the name has none.
std::string lower_extension(const std::string& path);

// "image/png" or "image/jpeg" from the leading bytes, "" for anything else (glTF allows only those).
std::string sniff_image_mime(const uint8_t* data, size_t n);

// Whitespace-separated tokens of one line (spaces, tabs, CR).
std::vector<std::string_view> split_tokens(std::string_view line);

// Strict, locale-independent parses of a whole token; false when it is not a number.
bool parse_float(std::string_view s, float* out);
bool parse_double(std::string_view s, double* out);
bool parse_int64(std::string_view s, int64_t* out);

}  // namespace pup::io
