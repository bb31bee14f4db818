# fd_link_allocator(target): link tcmalloc_minimal into an executable (see DESIGN.md: glibc malloc's
# first-touch page cost makes LibTorch training 2-4x slower on these machines).
function(fd_link_allocator target)
  if(FD_USE_TCMALLOC AND FD_TCMALLOC_LIBRARY)
    # --no-as-needed: nothing references tcmalloc symbols directly; it replaces malloc at load.
    target_link_libraries(${target} PRIVATE -Wl,--no-as-needed ${FD_TCMALLOC_LIBRARY} -Wl,--as-needed)
  endif()
endfunction()

# fd_add_test_sources(target src...): add GoogleTest sources to the one test executable.
function(fd_add_test_sources target)
  target_sources(${target} PRIVATE ${ARGN})
endfunction()
