// a wrong type
#declare V = <1, 2, 3>;
camera { angle V }
