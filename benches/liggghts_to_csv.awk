# A LIGGGHTS data file (id type diameter density x y z; z normal to the wall)
# to dustcake's particles CSV (x, y normal to the plate, z, radius), for the
# benchmark scripts: awk -f benches/liggghts_to_csv.awk FILE.data > FILE.csv
BEGIN { print "x,y,z,radius" }
/^Atoms/ { atoms = 1; next }
atoms && NF >= 7 { printf "%s,%s,%s,%.10e\n", $5, $7, $6, $3 / 2 }
