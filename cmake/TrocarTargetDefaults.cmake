# Per-target defaults: C++20, PRIVATE warnings, optional -Werror and sanitizers.
# One function instead of global add_compile_options(), so downstream projects
# and third-party headers are never affected.

function(trocar_target_defaults tgt)
  get_target_property(_type ${tgt} TYPE)
  if(_type STREQUAL "INTERFACE_LIBRARY")
    target_compile_features(${tgt} INTERFACE cxx_std_20)
    return()
  endif()
  target_compile_features(${tgt} PUBLIC cxx_std_20)
  set_target_properties(${tgt} PROPERTIES CXX_EXTENSIONS OFF POSITION_INDEPENDENT_CODE ON)
  target_compile_options(${tgt} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
                                        $<$<BOOL:${TROCAR_WERROR}>:-Werror>)
endfunction()

# Sanitizers apply to everything built in the tree (libraries, tests, tools) so that
# instrumented and uninstrumented code never mix; they are a build-wide choice.
# Eigen switches to its own aligned malloc under ASan (__SANITIZE_ADDRESS__), while the
# uninstrumented PCL libraries allocate Eigen-aligned point vectors with plain malloc: a cloud
# filled inside PCL and freed in our code would then be freed the wrong way. glibc's (and ASan's)
# malloc is 16-byte aligned, which is all Eigen needs without AVX, so keep plain malloc everywhere.
if(TROCAR_SANITIZE)
  set(_san "-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all -DEIGEN_MALLOC_ALREADY_ALIGNED=1")
  string(APPEND CMAKE_CXX_FLAGS " ${_san}")
  string(APPEND CMAKE_EXE_LINKER_FLAGS " -fsanitize=address,undefined")
  string(APPEND CMAKE_SHARED_LINKER_FLAGS " -fsanitize=address,undefined")
endif()

# Fuzzing (tests/fuzz): the tree is built for libFuzzer (-fsanitize=fuzzer-no-link), its coverage
# tracing restricted to the readers; only the harnesses link libFuzzer itself (-fsanitize=fuzzer),
# so the unit tests keep their own main and run in the same tree.
if(TROCAR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "TROCAR_FUZZ needs clang (CXX=clang++): libFuzzer is part of clang")
  endif()
  # Coverage tracing in the readers only (tests/fuzz/coverage_allow.txt, coverage_ignore.txt): the
  # lists' hash is part of the flags, so that editing them rebuilds what they decide.
  set(_lists ${CMAKE_SOURCE_DIR}/tests/fuzz/coverage_allow.txt ${CMAKE_SOURCE_DIR}/tests/fuzz/coverage_ignore.txt)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_lists})
  file(MD5 ${CMAKE_SOURCE_DIR}/tests/fuzz/coverage_allow.txt _allow_md5)
  file(MD5 ${CMAKE_SOURCE_DIR}/tests/fuzz/coverage_ignore.txt _ignore_md5)
  string(SUBSTRING "${_allow_md5}${_ignore_md5}" 0 16 _lists_hash)
  string(APPEND CMAKE_CXX_FLAGS " -fsanitize=fuzzer-no-link -fsanitize-coverage-allowlist=${CMAKE_SOURCE_DIR}/tests/fuzz/coverage_allow.txt"
                                " -fsanitize-coverage-ignorelist=${CMAKE_SOURCE_DIR}/tests/fuzz/coverage_ignore.txt"
                                " -DTROCAR_COVERAGE_LISTS=${_lists_hash}")
endif()

# Declares the library of one top-level module: target trocar_<name>, alias trocar::<name>,
# exported as trocar::<name>, headers under <module>/include/trocar/<name>/.
# A module without sources yet is an INTERFACE library carrying only its dependencies.
function(trocar_add_module name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  set(tgt trocar_${name})
  if(ARG_SOURCES)
    add_library(${tgt} ${ARG_SOURCES})
    set(_scope PUBLIC)
  else()
    add_library(${tgt} INTERFACE)
    set(_scope INTERFACE)
  endif()
  add_library(trocar::${name} ALIAS ${tgt})
  set_target_properties(${tgt} PROPERTIES EXPORT_NAME ${name} OUTPUT_NAME trocar_${name})
  trocar_target_defaults(${tgt})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/include)
    target_include_directories(${tgt} ${_scope}
      $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
      $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
    install(DIRECTORY include/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  endif()
  if(ARG_PUBLIC_DEPS)
    target_link_libraries(${tgt} ${_scope} ${ARG_PUBLIC_DEPS})
  endif()
  if(ARG_PRIVATE_DEPS)
    target_link_libraries(${tgt} PRIVATE ${ARG_PRIVATE_DEPS})
  endif()
  install(TARGETS ${tgt} EXPORT trocarTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endfunction()
