" .mdl files are MDL (editors/vim/syntax/mdl.vim).
autocmd BufRead,BufNewFile *.mdl setfiletype mdl
